"""SQLModel tables and the API schemas built on them (one family per entity: Base, table, Create, Public).

Raw samples are stored in chunks of at most one second, one row per chunk (never one row per sample):
``SampleChunk.data`` is ``count`` little-endian float64 times followed by a ``(count, 18)`` little-endian
float32 array in the recording CSV column order without ``t`` (gyr1, acc1, mag1, gyr2, acc2, mag2; NaN
where a sample has no magnetometer reading). ``AngleChunk.data`` (same ``seq``) is a ``(count, 2)``
float32 array: ``angle_deg`` (flexion +, zero-pose bias applied, NaN before the first estimate) and
``axis_spread_deg``. Only portable column types are used, so PostgreSQL works as well as SQLite.
"""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict
from pydantic import Field as PydField
from sqlalchemy import JSON, Column, DateTime, LargeBinary, Text, UniqueConstraint
from sqlmodel import Field, SQLModel

Exercise = Literal["walking", "squats", "knee-extension", "free"]
Leg = Literal["left", "right", "unknown"]


def utcnow() -> datetime:
    return datetime.now(UTC)


class SessionStatus(StrEnum):
    created = "created"
    running = "running"
    stopped = "stopped"  # stopped by a user
    completed = "completed"  # the source ended (a replayed recording reached its end)
    failed = "failed"
    interrupted = "interrupted"  # the server died (kill -9, power loss) while the session was running


MAX_ID = 2**31 - 1
"""Largest id the API accepts (ids beyond it cannot exist and would overflow some backends)."""


# --- users, login tokens, share links, audit log ----------------------------------------------------


class User(SQLModel, table=True):
    """A clinician (or an admin, who sees every subject and session). Passwords: argon2id hashes."""

    __tablename__ = "users"
    id: int | None = Field(default=None, primary_key=True)
    username: str = Field(max_length=64, unique=True, index=True)
    password_hash: str = Field(max_length=255)
    is_admin: bool = False
    is_active: bool = True
    created_at: datetime = Field(default_factory=utcnow, sa_type=DateTime(timezone=True))


class AuthToken(SQLModel, table=True):
    """One login: the SHA-256 of the bearer/cookie token (the token itself is never stored) and the CSRF
    token that cookie-authenticated state-changing requests must echo in ``X-CSRF-Token``."""

    __tablename__ = "auth_tokens"
    id: int | None = Field(default=None, primary_key=True)
    user_id: int = Field(foreign_key="users.id", ondelete="CASCADE", index=True)
    token_hash: str = Field(max_length=64, unique=True, index=True)
    csrf_token: str = Field(max_length=64)
    created_at: datetime = Field(default_factory=utcnow, sa_type=DateTime(timezone=True))
    expires_at: datetime = Field(sa_type=DateTime(timezone=True))


class ShareLink(SQLModel, table=True):
    """Read-only remote monitoring of one session: watch it live until ``expires_at`` or revocation."""

    __tablename__ = "share_links"
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", ondelete="CASCADE", index=True)
    token_hash: str = Field(max_length=64, unique=True, index=True)
    created_by: int | None = Field(default=None, foreign_key="users.id", ondelete="SET NULL")
    created_at: datetime = Field(default_factory=utcnow, sa_type=DateTime(timezone=True))
    expires_at: datetime = Field(sa_type=DateTime(timezone=True))
    revoked_at: datetime | None = Field(default=None, sa_type=DateTime(timezone=True))
    note: str = Field(default="", max_length=200)


class AuditEvent(SQLModel, table=True):
    """Who did what when: exports, logins, share links, deletions. No foreign keys on purpose: the trail
    outlives the user and the session it names."""

    __tablename__ = "audit_log"
    id: int | None = Field(default=None, primary_key=True)
    at: datetime = Field(default_factory=utcnow, sa_type=DateTime(timezone=True), index=True)
    user_id: int | None = None
    username: str = Field(default="", max_length=64)
    action: str = Field(max_length=64, index=True)
    session_id: int | None = Field(default=None, index=True)
    client: str = Field(default="", max_length=100)
    detail: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))


Username = Annotated[str, PydField(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")]


class LoginRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    username: str = PydField(min_length=1, max_length=64)
    password: str = PydField(min_length=1, max_length=1024)


class UserPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    username: str
    is_admin: bool
    is_active: bool
    created_at: datetime


class LoginResponse(BaseModel):
    access_token: str = PydField(description="Use as `Authorization: Bearer ...` or `?token=` on WebSockets.")
    token_type: Literal["bearer"] = "bearer"
    csrf_token: str = PydField(
        description="Send as `X-CSRF-Token` on cookie-authenticated POST/PATCH/DELETE."
    )
    expires_at: datetime
    user: UserPublic


class UserCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    username: Username
    password: str = PydField(min_length=10, max_length=1024)
    is_admin: bool = False


class ShareLinkCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    expires_in_s: int = PydField(default=3600, ge=60, le=7 * 86400, description="Lifetime, s (max 7 days).")
    note: str = PydField(default="", max_length=200, description="Who it is for (shown in the list).")


class ShareLinkPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    session_id: int
    created_by: int | None
    created_at: datetime
    expires_at: datetime
    revoked_at: datetime | None
    note: str


class ShareLinkCreated(ShareLinkPublic):
    token: str = PydField(description="Shown once. Watchers pass it as `?share=` (page, REST, WebSocket).")
    url: str = PydField(description="Dashboard URL that watches the session with this link.")


class AuditEventPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    at: datetime
    user_id: int | None
    username: str
    action: str
    session_id: int | None
    client: str
    detail: dict[str, Any]


# --- subjects ---------------------------------------------------------------------------------------


class SubjectBase(SQLModel):
    code: str = Field(min_length=1, max_length=64, description="Pseudonymous subject code, unique.")
    leg: str = Field(default="unknown", max_length=16, description="left, right or unknown.")
    notes: str = Field(default="", max_length=4000)


class Subject(SubjectBase, table=True):
    __tablename__ = "subjects"
    id: int | None = Field(default=None, primary_key=True)
    code: str = Field(max_length=64, unique=True, index=True)
    owner_id: int | None = Field(default=None, foreign_key="users.id", ondelete="SET NULL", index=True)
    created_at: datetime = Field(default_factory=utcnow, sa_type=DateTime(timezone=True))


class SubjectCreate(SQLModel):
    model_config = ConfigDict(extra="forbid")  # type: ignore[assignment]
    code: str = Field(min_length=1, max_length=64, description="Pseudonymous subject code, unique.")
    leg: Leg = "unknown"
    notes: str = Field(default="", max_length=4000)


class SubjectUpdate(SQLModel):
    model_config = ConfigDict(extra="forbid")  # type: ignore[assignment]
    code: str | None = Field(default=None, min_length=1, max_length=64)
    leg: Leg | None = None
    notes: str | None = Field(default=None, max_length=4000)


class SubjectPublic(SubjectBase):
    id: int
    owner_id: int | None = None
    created_at: datetime


# --- sessions ---------------------------------------------------------------------------------------


class KneeSession(SQLModel, table=True):
    """One measurement session: its source, its status and, once ended, its summary."""

    __tablename__ = "sessions"
    id: int | None = Field(default=None, primary_key=True)
    subject_id: int | None = Field(default=None, foreign_key="subjects.id", ondelete="SET NULL", index=True)
    owner_id: int | None = Field(default=None, foreign_key="users.id", ondelete="SET NULL", index=True)
    exercise: str = Field(max_length=32)
    placement: str = Field(default="", max_length=200)
    notes: str = Field(default="", max_length=4000)
    source_kind: str = Field(max_length=16)
    source: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    status: str = Field(default=SessionStatus.created.value, max_length=16, index=True)
    failure_reason: str | None = Field(default=None, max_length=4000)
    created_at: datetime = Field(default_factory=utcnow, sa_type=DateTime(timezone=True))
    started_at: datetime | None = Field(default=None, sa_type=DateTime(timezone=True))
    ended_at: datetime | None = Field(default=None, sa_type=DateTime(timezone=True))
    params: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))
    seed: int | None = None
    has_mag: bool = False
    n_samples: int = 0
    duration_s: float | None = None
    zero_pose_bias_deg: float | None = None
    rom_min_deg: float | None = None
    rom_max_deg: float | None = None
    rom_range_deg: float | None = None
    reps: int | None = None
    rep_rom_deg: list[float] | None = Field(default=None, sa_column=Column(JSON))
    j1: list[float] | None = Field(default=None, sa_column=Column(JSON))
    j2: list[float] | None = Field(default=None, sa_column=Column(JSON))
    axis_spread_deg: float | None = None
    reinitialisations: int | None = None
    # the pipeline's notes on the sensors, one per line: "magnetometers: ..." (pipeline.mag_frame's
    # decision), "gyro offsets: ..." (pipeline.gyro_offset), "timestamps: ..." (sample times rebuilt
    # from the stamps), "gyro range: ..." (pipeline.gyro_saturation); NULL when it had none, or
    # before it ended
    sensor_notes: str | None = Field(default=None, sa_type=Text)


class SampleChunk(SQLModel, table=True):
    """Up to one second of raw samples of one session (layout in the module docstring)."""

    __tablename__ = "sample_chunks"
    __table_args__ = (UniqueConstraint("session_id", "seq", name="uq_sample_chunks_session_seq"),)
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", ondelete="CASCADE", index=True)
    seq: int
    t0: float
    count: int
    data: bytes = Field(sa_column=Column(LargeBinary, nullable=False))


class AngleChunk(SQLModel, table=True):
    """The computed angle series for the raw chunk with the same ``seq``."""

    __tablename__ = "angle_chunks"
    __table_args__ = (UniqueConstraint("session_id", "seq", name="uq_angle_chunks_session_seq"),)
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", ondelete="CASCADE", index=True)
    seq: int
    t0: float
    count: int
    data: bytes = Field(sa_column=Column(LargeBinary, nullable=False))


class SessionEvent(SQLModel, table=True):
    """Something that happened in a session: zero pose set, axis re-initialised, source lost/regained."""

    __tablename__ = "session_events"
    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="sessions.id", ondelete="CASCADE", index=True)
    t: float | None = Field(default=None, description="Session time in s, when known.")
    created_at: datetime = Field(default_factory=utcnow, sa_type=DateTime(timezone=True))
    kind: str = Field(max_length=64)
    detail: dict[str, Any] = Field(default_factory=dict, sa_column=Column(JSON, nullable=False))


# --- API schemas ------------------------------------------------------------------------------------


class SimulatorSourceSpec(BaseModel):
    """A simulated two-IMU hinge in real time (``pipeline.simulate.LiveSimulator``)."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["simulator"] = "simulator"
    rate_hz: float = PydField(default=100.0, gt=0, le=1000, description="Sample rate, Hz.")
    seed: int | None = PydField(
        default=None, ge=0, le=2**32 - 1, description="Simulator seed; random if omitted."
    )


class SerialSourceSpec(BaseModel):
    """A serial bridge speaking the line protocol of docs/serial-protocol.md."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["serial"] = "serial"
    url: str = PydField(
        min_length=1,
        max_length=500,
        description="Any pyserial URL: /dev/ttyUSB0, socket://host:port, loop://",
    )
    baudrate: int = PydField(default=115200, ge=115200, le=4_000_000)


class ReplaySourceSpec(BaseModel):
    """A stored recording CSV (created by ``POST /api/recordings``)."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["replay"] = "replay"
    path: str
    realtime: bool = False


SourceSpec = Annotated[SimulatorSourceSpec | SerialSourceSpec, PydField(discriminator="kind")]


class SessionCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    exercise: Exercise = "free"
    subject_id: int | None = PydField(default=None, ge=1, le=MAX_ID)
    placement: str = PydField(default="", max_length=200, description="Free text: where the sensors sit.")
    notes: str = PydField(default="", max_length=4000)
    source: SourceSpec = PydField(default_factory=SimulatorSourceSpec)
    seed: int | None = PydField(
        default=None, ge=0, le=2**32 - 1, description="Particle-filter seed; random when omitted."
    )
    params: dict[str, Any] = PydField(
        default_factory=dict, description="Overrides of pipeline.PipelineParams fields, by name."
    )


class SessionPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    subject_id: int | None
    owner_id: int | None = None
    exercise: str
    placement: str
    notes: str
    source_kind: str
    source: dict[str, Any]
    status: str
    failure_reason: str | None
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    params: dict[str, Any]
    seed: int | None
    has_mag: bool
    n_samples: int
    duration_s: float | None
    zero_pose_bias_deg: float | None
    rom_min_deg: float | None
    rom_max_deg: float | None
    rom_range_deg: float | None
    reps: int | None
    rep_rom_deg: list[float] | None
    j1: list[float] | None
    j2: list[float] | None
    axis_spread_deg: float | None
    reinitialisations: int | None
    sensor_notes: str | None = PydField(
        default=None,
        description="Once ended: the pipeline's notes on the sensors, one per line ('magnetometers: ...',"
        " 'gyro offsets: ...', 'timestamps: ...', 'gyro range: ...'); null when it had none.",
    )
    live: dict[str, Any] | None = PydField(
        default=None, description="While running: the latest frame's values and the source counters."
    )


class SessionEventPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    t: float | None
    created_at: datetime
    kind: str
    detail: dict[str, Any]


class ZeroPoseResult(BaseModel):
    zero_pose_bias_deg: float


class ErrorBody(BaseModel):
    detail: str
