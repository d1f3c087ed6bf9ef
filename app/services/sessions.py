"""Session worker lifecycle: pipeline hosts (processes or a thread), result dispatch, DB writes.

The server process never runs a pipeline itself unless ``worker_processes`` is 0. Each host (see
``app.services.host``) serves several sessions; new sessions go to the host with the fewest. A reader
thread per host takes the host's result batches off its queue, hands frames to the hub on the event
loop and DB work to the single ``DbWriter`` thread (so event and summary writes stay in order). Raw
samples never pass through here: each host stores its sessions' chunks itself (``app.services.storage``)
before it sends the tick's results, so a busy server process cannot delay storage and a session's
"ended" always follows its last chunk.
A host process that dies takes only its own sessions down (marked failed) and is restarted.

All public methods are thread-safe: routes call them from the threadpool, the WebSocket from the loop.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import itertools
import logging
import multiprocessing
import queue
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from sqlalchemy.engine import Engine
from sqlmodel import Session

from app import crud
from app.models import KneeSession, SessionStatus
from app.services import wire
from app.services.host import build_params, host_process_main, params_json, run_host
from app.services.hub import AnglesMessage, Hub, Message, ParticlesMessage, TextMessage
from app.services.storage import ChunkStore

log = logging.getLogger(__name__)

START_TIMEOUT_S = 60.0  # a fresh host process imports numpy/numba first
STOP_TIMEOUT_S = 15.0


class SessionError(Exception):
    """A lifecycle request that cannot be done now (e.g. stopping a session that is not running)."""


class DbWriter:
    """One thread that performs every write the workers cause, in submission order."""

    def __init__(self, engine: Engine) -> None:
        self._engine = engine
        self._q: queue.Queue[tuple[Callable[[Session], None], concurrent.futures.Future[None] | None] | None]
        self._q = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="db-writer", daemon=True)
        self._thread.start()
        self.errors = 0

    def submit(self, fn: Callable[[Session], None]) -> concurrent.futures.Future[None]:
        fut: concurrent.futures.Future[None] = concurrent.futures.Future()
        self._q.put((fn, fut))
        return fut

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            fn, fut = item
            try:
                with Session(self._engine, expire_on_commit=False) as db:
                    fn(db)
            except Exception as err:
                self.errors += 1
                log.exception("database write failed")
                if fut is not None:
                    fut.set_exception(err)
                continue
            if fut is not None:
                fut.set_result(None)

    def close(self) -> None:
        self._q.put(None)
        self._thread.join(timeout=30)


@dataclasses.dataclass
class _Live:
    host: _Host
    started: concurrent.futures.Future[None] = dataclasses.field(default_factory=concurrent.futures.Future)
    ended: concurrent.futures.Future[str] = dataclasses.field(default_factory=concurrent.futures.Future)
    latest: dict[str, Any] = dataclasses.field(default_factory=dict)
    counters: dict[str, Any] = dataclasses.field(default_factory=dict)
    storage: dict[str, Any] = dataclasses.field(default_factory=dict)
    stopping: bool = False


class _Host:
    """One pipeline host (a spawned process, or a thread when ``in_thread``) and its reader thread."""

    def __init__(
        self, name: str, *, in_thread: bool, engine: Engine, on_batch: Callable[[_Host, list[Any]], None]
    ) -> None:
        self.name = name
        self.in_thread = in_thread
        self.engine = engine
        self.on_batch = on_batch
        self.sessions: set[int] = set()
        self._closing = threading.Event()
        self.ready = threading.Event()
        self._start()

    def _start(self) -> None:
        self.ready.clear()
        if self.in_thread:
            self.commands: Any = queue.Queue()
            self.results: Any = queue.Queue()
            self.worker: threading.Thread | multiprocessing.process.BaseProcess = threading.Thread(
                target=run_host,
                args=(self.commands, self.results, ChunkStore(lambda: self.engine)),
                name=self.name,
                daemon=True,
            )
            self.ready.set()
        else:
            ctx = multiprocessing.get_context("spawn")
            self.commands = ctx.Queue()
            self.results = ctx.Queue()
            url = self.engine.url.render_as_string(hide_password=False)
            self.worker = ctx.Process(
                target=host_process_main, args=(self.commands, self.results, url), name=self.name, daemon=True
            )
        self.worker.start()
        self.reader = threading.Thread(target=self._read, name=f"{self.name}-reader", daemon=True)
        self.reader.start()

    def send(self, cmd: tuple[Any, ...]) -> None:
        self.commands.put(cmd)

    def alive(self) -> bool:
        return self.worker.is_alive()

    def _read(self) -> None:
        while True:
            try:
                batch = self.results.get(timeout=0.5)
            except queue.Empty:
                if self._closing.is_set() and not self.alive():
                    return
                if not self.alive():
                    if not self._closing.is_set():
                        self.on_batch(self, [("host_died", self._exit_description())])
                    return
                continue
            except (EOFError, OSError):
                if not self._closing.is_set():
                    self.on_batch(self, [("host_died", self._exit_description())])
                return
            if batch and batch[0] == ("ready",):
                self.ready.set()
                continue
            self.on_batch(self, batch)

    def _exit_description(self) -> str:
        code = getattr(self.worker, "exitcode", None)
        return f"pipeline host {self.name} died (exit code {code})"

    def restart(self) -> None:
        self.sessions.clear()
        if not self._closing.is_set():
            self._start()

    def close(self, timeout: float = 10.0) -> None:
        self._closing.set()
        with contextlib.suppress(ValueError, OSError):
            self.commands.put(("shutdown",))
        self.worker.join(timeout=timeout)
        if isinstance(self.worker, multiprocessing.process.BaseProcess) and self.worker.is_alive():
            self.worker.terminate()
            self.worker.join(timeout=2)
        self.reader.join(timeout=timeout)
        if not self.in_thread:
            for q in (self.commands, self.results):
                q.close()
                q.join_thread()


class SessionManager:
    def __init__(
        self, *, engine: Engine, hub: Hub, loop: asyncio.AbstractEventLoop, worker_processes: int
    ) -> None:
        self.engine = engine
        self.hub = hub
        self.loop = loop
        self.db = DbWriter(engine)
        self._lock = threading.RLock()
        self._live: dict[int, _Live] = {}
        self._replies: dict[int, concurrent.futures.Future[float]] = {}
        self._req = itertools.count(1)
        url = engine.url
        if worker_processes and url.get_backend_name() == "sqlite" and url.database in (None, "", ":memory:"):
            raise ValueError(
                f"database {url!s}: worker processes store samples themselves and cannot share an"
                " in-memory SQLite database; use a file, or KNEE_WORKER_PROCESSES=0"
            )
        n = max(worker_processes, 1)
        self.hosts = [
            _Host(f"knee-host-{i}", in_thread=worker_processes == 0, engine=engine, on_batch=self._on_batch)
            for i in range(n)
        ]

    # --- public API -----------------------------------------------------------------------------

    def is_live(self, session_id: int) -> bool:
        with self._lock:
            return session_id in self._live

    def live_ids(self) -> list[int]:
        with self._lock:
            return list(self._live)

    def live_info(self, session_id: int) -> dict[str, Any] | None:
        with self._lock:
            live = self._live.get(session_id)
            if live is None:
                return None
            return {
                **live.latest,
                "source": dict(live.counters),
                "storage": dict(live.storage),
                "viewers": self.hub_viewers(session_id),
            }

    def hub_viewers(self, session_id: int) -> int:
        return self.hub.viewer_count(session_id)

    def start(self, row: KneeSession, *, wait: bool = True) -> None:
        """Start the worker of a 'created' session (the caller has checked the status)."""
        assert row.id is not None
        sid = row.id
        # a session without a seed of its own gets its id: its pipeline (and simulator) are repeatable
        seed = row.seed if row.seed is not None else sid
        params = params_json(build_params(row.params))  # ValueError: the caller reports 422
        spec = {
            "source": row.source,
            "exercise": row.exercise,
            "seed": seed,
            "params": dict(row.params),
        }
        with self._lock:
            if sid in self._live:
                raise SessionError(f"session {sid} is already running")
            host = min(self.hosts, key=lambda h: len(h.sessions))
            host.sessions.add(sid)
            live = _Live(host=host)
            self._live[sid] = live
        with Session(self.engine) as db:
            crud.mark_started(db, sid, params=params, seed=seed)
        host.send(("start", sid, spec))
        self._publish(sid, TextMessage({"type": "status", "session_id": sid, "status": "running"}))
        if wait:
            futs: list[concurrent.futures.Future[Any]] = [live.started, live.ended]
            concurrent.futures.wait(futs, timeout=START_TIMEOUT_S, return_when="FIRST_COMPLETED")

    def stop(self, session_id: int, *, timeout: float = STOP_TIMEOUT_S) -> str:
        """Stop a live session; returns its end status once the summary is written."""
        with self._lock:
            live = self._live.get(session_id)
            if live is None:
                raise SessionError(f"session {session_id} is not running")
            live.stopping = True
        live.host.send(("stop", session_id))
        try:
            return live.ended.result(timeout=timeout)
        except concurrent.futures.TimeoutError as err:
            raise SessionError(f"session {session_id} did not stop within {timeout:.0f} s") from err

    def zero_pose(self, session_id: int, *, timeout: float = 5.0) -> concurrent.futures.Future[float]:
        """Ask the worker to set the zero pose now; the future resolves to the bias (deg)."""
        with self._lock:
            live = self._live.get(session_id)
            if live is None:
                raise SessionError(f"session {session_id} is not running")
            req = next(self._req)
            fut: concurrent.futures.Future[float] = concurrent.futures.Future()
            self._replies[req] = fut
        live.host.send(("zero_pose", session_id, req))
        return fut

    def wait_ended(self, session_id: int, timeout: float) -> str | None:
        with self._lock:
            live = self._live.get(session_id)
        if live is None:
            return None
        try:
            return live.ended.result(timeout=timeout)
        except concurrent.futures.TimeoutError:
            return None

    def shutdown(self) -> None:
        """Stop every live session (summaries written), then the hosts and the DB writer."""
        for sid in self.live_ids():
            try:
                self.stop(sid, timeout=10.0)
            except SessionError:
                log.warning("session %s did not stop cleanly", sid)
        for host in self.hosts:
            host.close()
        self.db.close()

    # --- result dispatch (reader threads) -------------------------------------------------------

    def _publish(self, sid: int, msg: Message) -> None:
        self.loop.call_soon_threadsafe(self.hub.publish, sid, msg)

    def _on_batch(self, host: _Host, batch: list[Any]) -> None:
        to_hub: list[tuple[int, Message]] = []
        for msg in batch:
            try:
                self._dispatch(host, msg, to_hub)
            except Exception:
                log.exception("dispatching %r failed", msg[0])
        if to_hub:
            with contextlib.suppress(RuntimeError):  # the loop is closed: shutting down
                self.loop.call_soon_threadsafe(self.hub.publish_many, to_hub)

    def _dispatch(self, host: _Host, msg: tuple[Any, ...], to_hub: list[tuple[int, Message]]) -> None:
        op = msg[0]
        if op == "frames":
            sid, raw = msg[1], msg[2]
            to_hub.append((sid, AnglesMessage(raw)))
            last = np.frombuffer(raw, dtype=wire.FRAME_DTYPE)[-1:]
            with self._lock:
                live = self._live.get(sid)
                if live is not None and len(last):
                    live.latest = _latest(last[0])
        elif op == "particles":
            to_hub.append((msg[1], ParticlesMessage(msg[2], msg[3])))
        elif op == "store_error":
            _, sid, reason, dropped = msg
            log.error("session %s: %s (%d samples dropped)", sid, reason, dropped)
        elif op == "event":
            _, sid, t, kind, detail = msg
            self.db.submit(lambda db: crud.add_event(db, sid, kind=kind, t=t, detail=detail))
            to_hub.append(
                (sid, TextMessage({"type": "event", "session_id": sid, "event": kind, "t": t, **detail}))
            )
        elif op == "status":
            sid, counters, storage = msg[1], msg[2], msg[3]
            with self._lock:
                live = self._live.get(sid)
                if live is not None:
                    live.counters = counters
                    live.storage = storage
            body = {"type": "status", "session_id": sid, "status": "running", "source": counters}
            to_hub.append((sid, TextMessage({**body, "storage": storage})))
        elif op == "started":
            with self._lock:
                live = self._live.get(msg[1])
            if live is not None and not live.started.done():
                live.started.set_result(None)
        elif op == "ended":
            self._ended(msg[1], msg[2], msg[3], msg[4], to_hub)
        elif op == "reply":
            _, req, ok, value = msg
            with self._lock:
                fut = self._replies.pop(req, None)
            if fut is not None:
                if ok:
                    fut.set_result(value)
                else:
                    fut.set_exception(SessionError(str(value)))
        elif op == "host_died":
            reason = msg[1]
            log.error(reason)
            with self._lock:
                sids = list(host.sessions)
            for sid in sids:
                self._ended(sid, "failed", {}, reason, to_hub)
            host.restart()

    def _ended(
        self,
        sid: int,
        status: str,
        summary: dict[str, Any],
        reason: str | None,
        to_hub: list[tuple[int, Message]],
    ) -> None:
        with self._lock:
            live = self._live.pop(sid, None)
            if live is not None:
                live.host.sessions.discard(sid)
        end_status = SessionStatus(status)
        fut = self.db.submit(
            lambda db: crud.finish_session(db, sid, status=end_status, summary=summary, reason=reason)
        )
        if reason:
            log.warning("session %s failed: %s", sid, reason)
        body = {"type": "status", "session_id": sid, "status": status, "reason": reason, "summary": summary}
        if live is not None:
            if not live.started.done():
                live.started.set_result(None)
            done = live.ended

            def _resolve(_f: concurrent.futures.Future[None]) -> None:
                if not done.done():
                    done.set_result(status)

            fut.add_done_callback(_resolve)
        to_hub.append((sid, TextMessage(body)))


def _latest(rec: Any) -> dict[str, Any]:
    def num(x: Any) -> float | None:
        x = float(x)
        return x if np.isfinite(x) else None

    return {
        "t": float(rec["t"]),
        "angle_deg": num(rec["angle_deg"]),
        "rom_min_deg": num(rec["rom_min_deg"]),
        "rom_max_deg": num(rec["rom_max_deg"]),
        "reps": int(rec["reps"]),
        "zero_pose_bias_deg": num(rec["zero_pose_bias_deg"]),
        "j1": [float(x) for x in rec["j1"]],
        "j2": [float(x) for x in rec["j2"]],
        "axis_spread_deg": num(rec["axis_spread_deg"]),
        "converged": bool(int(rec["flags"]) & wire.FLAG_CONVERGED),
        "zero_pending": bool(int(rec["flags"]) & wire.FLAG_ZERO_PENDING),
        "samples": int(rec["index"]) + 1,
    }
