"""The serial line protocol: checksums, field counts, fragments; the parser never raises."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from app.services.serial_protocol import LineParser, checksum, format_line, parse_line

ROW = [
    0.5,
    0.01,
    -0.02,
    0.03,
    0.1,
    0.2,
    9.8,
    20.0,
    -5.0,
    40.0,
    0.04,
    0.05,
    0.06,
    9.7,
    0.3,
    0.2,
    None,
    None,
    None,
]


def _line(payload: bytes) -> bytes:
    return payload + b"*%02X\n" % checksum(payload)


def test_checksum_is_nmea_xor() -> None:
    assert checksum(b"GPGLL,5300.97914,N,00259.98174,E,125926,A") == 0x28  # a textbook NMEA sentence


def test_format_then_parse_round_trips_and_empty_mag_is_none() -> None:
    s = parse_line(format_line(ROW).rstrip(b"\r\n"))
    assert s.t == 0.5 and s.mag2 is None
    np.testing.assert_array_equal(s.mag1, [20.0, -5.0, 40.0])
    np.testing.assert_array_equal(s.acc2, [9.7, 0.3, 0.2])
    six = parse_line(format_line([ROW[0], *ROW[1:7], *ROW[10:16]]).rstrip(b"\r\n"))
    assert six.mag1 is None and six.mag2 is None


def test_parser_counts_each_kind_of_bad_line() -> None:
    good = format_line(ROW)
    p = LineParser()
    stream = (
        b"tail of an old line*7F\n"  # first line after connecting: dropped as partial
        + good
        + b"# comment\n"
        + good.replace(b"0.5,", b"0.6,")  # checksum no longer matches
        + format_line([1.0, 2.0, 3.0])
        + _line(b"2.0," + b",".join([b"x"] * 18))
        + format_line([3.0, math.inf, *ROW[2:]])
        + format_line([0.1, *ROW[1:]])  # time goes backwards
        + b"no checksum at all\n"
        + format_line([4.0, *ROW[1:]])
    )
    out = []
    for i in range(0, len(stream), 7):  # arbitrary fragmentation
        out += p.feed(stream[i : i + 7])
    assert [s.t for s in out] == [0.5, 4.0]
    c = p.counters
    assert (c["partial"], c["comments"], c["bad_checksum"], c["bad_field_count"]) == (1, 1, 1, 1)
    assert (c["bad_number"], c["non_finite"], c["out_of_order"], c["garbage"]) == (1, 1, 1, 1)


def test_overlong_line_is_dropped_and_parser_recovers() -> None:
    p = LineParser()
    p.feed(b"\n")
    assert p.feed(b"A" * 5000) == []
    assert p.counters["overlong"] == 1
    assert len(p.feed(b"\n" + format_line([9.0, *ROW[1:]]))) == 1


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=64), max_size=30))
def test_parser_never_raises_on_arbitrary_bytes(chunks: list[bytes]) -> None:
    p = LineParser()
    for c in chunks:
        for s in p.feed(c):
            assert np.isfinite(s.gyr1).all() and math.isfinite(s.t)
