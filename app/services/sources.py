"""Sample sources behind one interface: simulator, replay of a recording, serial bridge.

A source is polled by its session's worker: ``poll(max_samples)`` returns the samples that have arrived
since the last call, each with its wall-clock arrival time (``time.time()`` s), never blocking. Real-time
sources (simulator, real-time replay) deliver a sample once the wall clock has reached it, so the arrival
time is the instant the sample came to exist. ``counters()`` reports status counters (bad lines,
reconnects, progress ...), ``drain_events()`` source events such as ``source_lost`` / ``source_regained``,
and ``finished`` turns true when a finite source is exhausted.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections import deque
from collections.abc import Iterator
from typing import Any, Protocol

import serial

from app.services.serial_protocol import LineParser
from pipeline.recording import Recording, Sample

TimedSample = tuple[float, Sample]
"""(wall-clock arrival time in s since the epoch, sample)."""


class Source(Protocol):
    kind: str
    rate_hz: float | None  # the nominal sample rate when the source knows it (simulator, recording)
    timestamps: str  # what its stamps are: one of PipelineParams.timestamps (pipeline.knee.TIMESTAMP_KINDS)

    @property
    def finished(self) -> bool: ...

    def poll(self, max_samples: int) -> list[TimedSample]: ...

    def counters(self) -> dict[str, Any]: ...

    def drain_events(self) -> list[tuple[str, dict[str, Any]]]: ...

    def close(self) -> None: ...


class IteratorSource:
    """Paces an iterator of Samples to the wall clock (the simulator), or runs it as fast as polled.

    The first sample is due at the first ``poll``; sample ``k`` is due ``t_k - t_0`` seconds later.
    """

    def __init__(
        self,
        samples: Iterator[Sample],
        *,
        kind: str = "simulator",
        realtime: bool = True,
        rate_hz: float | None = None,
        timestamps: str = "auto",
    ) -> None:
        self.kind = kind
        self.rate_hz = rate_hz
        self.timestamps = timestamps
        self._it = samples
        self._realtime = realtime
        self._next: Sample | None = None
        self._exhausted = False
        self._t0_sample = 0.0
        self._t0_wall: float | None = None
        self._delivered = 0

    @property
    def finished(self) -> bool:
        return self._exhausted and self._next is None

    def _peek(self) -> Sample | None:
        if self._next is None and not self._exhausted:
            try:
                self._next = next(self._it)
            except StopIteration:
                self._exhausted = True
        return self._next

    def poll(self, max_samples: int) -> list[TimedSample]:
        now = time.time()
        out: list[TimedSample] = []
        while len(out) < max_samples:
            s = self._peek()
            if s is None:
                break
            if self._t0_wall is None:
                self._t0_wall, self._t0_sample = now, s.t
            due = self._t0_wall + (s.t - self._t0_sample)
            if self._realtime and due > now:
                break
            out.append((due if self._realtime else now, s))
            self._next = None
        self._delivered += len(out)
        return out

    def counters(self) -> dict[str, Any]:
        return {"samples": self._delivered}

    def drain_events(self) -> list[tuple[str, dict[str, Any]]]:
        return []

    def close(self) -> None:
        self._exhausted = True
        self._next = None


class ReplaySource(IteratorSource):
    """A whole recording, in real time or as fast as the worker polls it (with progress counters)."""

    def __init__(self, recording: Recording, *, realtime: bool) -> None:
        from pipeline.knee import recording_params

        self._n = len(recording)
        # what ``process`` would take from the whole file: the rate, and whether the stamps are a
        # host's arrival times of packets or scatter about a regular clock (then the pipeline
        # rebuilds the sample times)
        known = recording_params(recording)
        super().__init__(
            (recording.sample(k) for k in range(self._n)),
            kind="replay",
            realtime=realtime,
            rate_hz=known.rate_hz if self._n > 1 else None,
            timestamps=known.timestamps,
        )

    def counters(self) -> dict[str, Any]:
        return {"samples": self._delivered, "total": self._n, "progress": self._delivered / max(self._n, 1)}


class SerialSource:
    """A serial bridge (docs/serial-protocol.md) read by a background thread; reconnects on port loss.

    ``url`` is anything ``serial.serial_for_url`` opens: ``/dev/ttyUSB0``, ``socket://host:port``,
    ``loop://``. Read errors close the port; it is reopened with a back-off of 0.2 s doubling to 5 s.
    Events: ``source_lost``/``source_regained`` (port), ``source_silent``/``source_resumed`` (connected
    but no valid sample for ``SILENT_S``), and the parser's ``gap``/``time_reset``.
    """

    RETRY_MIN_S = 0.2
    RETRY_MAX_S = 5.0
    SILENT_S = 1.0

    def __init__(self, url: str, *, baudrate: int = 115200, max_buffer: int = 10_000) -> None:
        self.kind = "serial"
        self.rate_hz: float | None = None  # whatever the bridge sends; the pipeline integrates each dt
        # the bridge's t column: the pipeline tells sample stamps from a host's packet arrival times
        # on the first intervals, as it measures the rate, and from stamps that scatter about a
        # regular clock as the gyroscopes' evidence comes (pipeline.jitter_clock.ClockTest)
        self.timestamps = "auto"
        self.url = url
        self.baudrate = baudrate
        self._parser = LineParser()
        self._buf: deque[TimedSample] = deque(maxlen=max_buffer)
        self._events: deque[tuple[str, dict[str, Any]]] = deque(maxlen=1000)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._stats = {
            "connects": 0,
            "disconnects": 0,
            "open_failures": 0,
            "bytes": 0,
            "overflow": 0,
            "silences": 0,
        }
        self._connected = False
        self._last_error = ""
        self._port: serial.SerialBase | None = None
        self._thread = threading.Thread(target=self._run, name=f"serial:{url}", daemon=True)
        self._thread.start()

    @property
    def finished(self) -> bool:
        return False

    def poll(self, max_samples: int) -> list[TimedSample]:
        with self._lock:
            n = min(max_samples, len(self._buf))
            return [self._buf.popleft() for _ in range(n)]

    def counters(self) -> dict[str, Any]:
        with self._lock:
            return {
                **self._stats,
                **self._parser.counters,
                "connected": self._connected,
                "last_error": self._last_error,
            }

    def drain_events(self) -> list[tuple[str, dict[str, Any]]]:
        with self._lock:
            self._events.extend((k, dict(d, url=self.url)) for k, d in self._parser.drain_events())
            out = list(self._events)
            self._events.clear()
            return out

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _event(self, kind: str, **detail: Any) -> None:
        with self._lock:
            self._events.append((kind, detail))

    def _open(self) -> serial.SerialBase | None:
        try:
            port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.05)
        except (serial.SerialException, OSError, ValueError) as err:
            with self._lock:
                self._stats["open_failures"] += 1
                self._last_error = str(err)
            return None
        with self._lock:
            self._stats["connects"] += 1
            self._connected = True
            self._parser.resync()
        return port

    def _run(self) -> None:
        delay = self.RETRY_MIN_S
        ever_connected = False
        while not self._stop.is_set():
            port = self._open()
            if port is None:
                self._stop.wait(delay)
                delay = min(delay * 2, self.RETRY_MAX_S)
                continue
            delay = self.RETRY_MIN_S
            if ever_connected:
                self._event("source_regained", url=self.url)
            ever_connected = True
            self._port = port
            try:
                self._read_until_error(port)
            finally:
                self._port = None
                with contextlib.suppress(serial.SerialException, OSError):
                    port.close()
        with self._lock:
            self._connected = False

    def _read_until_error(self, port: serial.SerialBase) -> None:
        last_sample = time.monotonic()
        silent = False
        while not self._stop.is_set():
            if not silent and time.monotonic() - last_sample > self.SILENT_S:
                # Connected, but no valid sample: a sensor or the bridge went quiet (or sends only junk).
                silent = True
                with self._lock:
                    self._stats["silences"] += 1
                self._event("source_silent", url=self.url, silent_s=self.SILENT_S)
            try:
                data = port.read(max(1, min(port.in_waiting, 65536)))
            except (serial.SerialException, OSError, TypeError) as err:
                # pyserial raises TypeError from a pty whose other end vanished mid-read.
                with self._lock:
                    self._stats["disconnects"] += 1
                    self._connected = False
                    self._last_error = str(err)
                self._event("source_lost", url=self.url, error=str(err))
                return
            if not data:
                continue
            now = time.time()
            with self._lock:
                self._stats["bytes"] += len(data)
                samples = self._parser.feed(data)
                if len(self._buf) + len(samples) > (self._buf.maxlen or 0):
                    self._stats["overflow"] += len(self._buf) + len(samples) - (self._buf.maxlen or 0)
                self._buf.extend((now, s) for s in samples)
            if samples:
                last_sample = time.monotonic()
                if silent:
                    silent = False
                    self._event("source_resumed", url=self.url)
