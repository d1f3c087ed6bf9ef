"""The 3-D leg view: one viser server (bound to 127.0.0.1) per live session that someone looks at.

A scene is created on the first request to ``/viser/{id}/`` for a live session and stopped when the
session ends (its final status message, or ``SessionManager.is_live`` turning false) or at shutdown. It
takes its frames from the hub exactly like a WebSocket viewer (own bounded drop-oldest queue), so a slow
scene never delays the worker; a hub task keeps only the newest frame and particle cloud, and the
scene's own thread applies them in one ``server.atomic()`` batch per update, at most ``MAX_RATE_HZ``
(the hub delivers ~25 angle batches/s, so ~25 updates/s), and only while a browser is connected.

Drawing (all frames ``T_parent_local``, quaternions wxyz): the knee sits at ``/leg``, earth axes (z up).
``/leg/thigh`` has x = the knee axis in earth coordinates ``a = R(q_earth_sensor1) j1`` and z = the
thigh's long axis, which is fixed in sensor-1 coordinates: earth-up seen from sensor 1 at the
reference instant (the first converged frame, taken again whenever the zero pose is set: the subject
stands straight then), made orthogonal to ``j1``. ``/leg/thigh/shank`` is the thigh frame turned about
the knee axis by the measured flexion, so the drawing always shows the measured angle. The IMU boxes
show each sensor's measured orientation (sensor 2 turned by the smallest rotation that puts its
``j2`` on the drawn knee axis, since without a magnetometer the two headings drift apart). The particle
cloud is drawn in sensor-1 coordinates around the knee: points ``0.3 m * j1`` of every particle.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

from app.services import wire
from app.services.hub import AnglesMessage, Hub, ParticlesMessage, TextMessage

log = logging.getLogger(__name__)

MAX_RATE_HZ = 30.0
LIVE_CHECK_S = 1.0
ENDED = frozenset({"stopped", "completed", "failed"})
THIGH_M, SHANK_M, CLOUD_M = 0.44, 0.42, 0.3
UP = np.array([0.0, 0.0, 1.0])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a wxyz quaternion ``q`` (normalised here)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 and np.isfinite(n) else None


def perpendicular_axis(j1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``u`` made orthogonal to the unit vector ``j1`` (any perpendicular when ``u`` is parallel)."""
    out = _unit(u - np.dot(u, j1) * j1)
    if out is None:
        helper = np.eye(3)[int(np.argmin(np.abs(j1)))]
        out = _unit(np.cross(j1, helper))
    assert out is not None
    return out


def min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) smallest rotation taking unit vector ``a`` onto unit vector ``b`` (Rodrigues; for nearly
    opposite vectors a half turn followed by a small rotation, which is as short up to ~1e-3 rad)."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-6:
        # (nearly) opposite: the formula below divides by 1 + c and loses ~1e-16 / (1 + c) of accuracy
        # (1e-5 at 1 + c ~ 1e-10), so first a half turn about a perpendicular (a -> -a), then the
        # well-conditioned small rotation -a -> b.
        p = perpendicular_axis(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        half: np.ndarray = 2 * np.outer(p, p) - np.eye(3)
        if c <= -1.0:
            return half
        turned: np.ndarray = min_rotation(-a, b) @ half
        return turned
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    out: np.ndarray = np.eye(3) + vx + vx @ vx / (1 + c)
    return out


@dataclass(frozen=True)
class LegPose:
    """What the scene shows for one frame; rotations as wxyz quaternions in their parent frame."""

    thigh_wxyz: np.ndarray  # /leg/thigh in /leg (earth axes)
    shank_wxyz: np.ndarray  # /leg/thigh/shank in /leg/thigh: flexion about local x (the knee axis)
    imu1_wxyz: np.ndarray  # sensor 1 in /leg/thigh
    imu2_wxyz: np.ndarray  # sensor 2 in /leg/thigh/shank
    sensor1_wxyz: np.ndarray  # sensor-1 frame in /leg (parent of the particle cloud)
    angle_deg: float


def leg_pose(rec: Any, u1: np.ndarray) -> LegPose | None:
    """The drawing of one ``wire.FRAME_DTYPE`` record; ``u1`` is the thigh long axis in sensor-1 coords.

    ``None`` while the frame has no finite angle or orientation.
    """
    angle = float(rec["angle_deg"])
    q1, q2 = np.asarray(rec["q1"], float), np.asarray(rec["q2"], float)
    j1, j2 = _unit(np.asarray(rec["j1"], float)), _unit(np.asarray(rec["j2"], float))
    if not np.isfinite(angle) or j1 is None or j2 is None or _unit(q1) is None or _unit(q2) is None:
        return None
    R1, R2 = quat_to_matrix(q1), quat_to_matrix(q2)
    x = R1 @ j1
    z = R1 @ perpendicular_axis(j1, u1)
    R_thigh = np.column_stack([x, np.cross(z, x), z])
    th = np.deg2rad(angle)
    R_knee = np.array([[1, 0, 0], [0, np.cos(th), -np.sin(th)], [0, np.sin(th), np.cos(th)]])
    R_shank = R_thigh @ R_knee
    R2_on_axis = min_rotation(R2 @ j2, x) @ R2
    return LegPose(
        thigh_wxyz=vtf.SO3.from_matrix(R_thigh).wxyz,
        shank_wxyz=vtf.SO3.from_matrix(R_knee).wxyz,
        imu1_wxyz=vtf.SO3.from_matrix(R_thigh.T @ R1).wxyz,
        imu2_wxyz=vtf.SO3.from_matrix(R_shank.T @ R2_on_axis).wxyz,
        sensor1_wxyz=q1 / np.linalg.norm(q1),
        angle_deg=angle,
    )


def cloud_points(particles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(points (N, 3) m in sensor-1 coords, colors (N, 3) uint8)`` of a ``wire.PARTICLE_DTYPE`` array.

    Both ends of the axis are drawn (its sign is arbitrary); heavier particles are darker.
    """
    j1 = particles["j1"].astype(np.float64)
    w = particles["weight"].astype(np.float64)
    rel = w / w.max() if len(w) and w.max() > 0 else np.zeros_like(w)
    pts = np.concatenate([CLOUD_M * j1, -CLOUD_M * j1])
    shade = (220 - 190 * np.concatenate([rel, rel])).astype(np.uint8)
    colors = np.column_stack([np.full_like(shade, 230), shade, np.full_like(shade, 40)])
    return pts.astype(np.float32), colors


class LegScene:
    """One session's viser server and scene, updated from its own thread (``offer`` never blocks)."""

    def __init__(self, session_id: int, *, host: str = "127.0.0.1") -> None:
        self.session_id = session_id
        with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner with its private port
            self.server = viser.ViserServer(host=host, port=0, verbose=False)
        self.port = self.server.get_port()
        self._lock = threading.Lock()
        self._frame: Any = None
        self._particles: np.ndarray | None = None
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._u1: np.ndarray | None = None
        self._bias: float | None = None
        self.updates = 0
        self.cpu_s = 0.0  # CPU time of this scene's update thread (building and queueing the updates)
        self._build()
        self._thread = threading.Thread(target=self._run, name=f"viser-scene-{session_id}", daemon=True)
        self._thread.start()

    def _build(self) -> None:
        s = self.server
        s.gui.configure_theme(show_share_button=False, show_logo=False, brand_color=(25, 90, 160))
        s.gui.main_panel.minimize()  # the leg, not viser's scene-tree panel, should fill the small iframe
        s.initial_camera.position = (1.4, -1.2, 0.9)
        s.initial_camera.look_at = (0.0, 0.0, 0.5)
        s.scene.set_up_direction("+z")
        sc = s.scene
        sc.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1, section_size=0.5)
        self.leg = sc.add_frame("/leg", show_axes=False, position=(0.0, 0.0, 0.5))
        self.thigh = sc.add_frame("/leg/thigh", show_axes=False)
        sc.add_cylinder(
            "/leg/thigh/segment",
            radius=0.06,
            height=THIGH_M,
            color=(70, 120, 200),
            position=(0, 0, THIGH_M / 2),
        )
        self.imu1 = sc.add_box(
            "/leg/thigh/imu", dimensions=(0.05, 0.035, 0.015), color=(30, 30, 30), position=(0, -0.07, 0.25)
        )
        sc.add_arrows(
            "/leg/thigh/knee_axis",
            points=np.array([[[-0.18, 0.0, 0.0], [0.26, 0.0, 0.0]]]),
            colors=(220, 40, 40),
            shaft_radius=0.012,
            head_radius=0.03,
            head_length=0.06,
        )
        sc.add_icosphere("/leg/thigh/knee", radius=0.065, color=(200, 200, 210))
        self.shank = sc.add_frame("/leg/thigh/shank", show_axes=False)
        sc.add_cylinder(
            "/leg/thigh/shank/segment",
            radius=0.05,
            height=SHANK_M,
            color=(60, 170, 110),
            position=(0, 0, -SHANK_M / 2),
        )
        self.imu2 = sc.add_box(
            "/leg/thigh/shank/imu",
            dimensions=(0.05, 0.035, 0.015),
            color=(30, 30, 30),
            position=(0, -0.06, -0.2),
        )
        sc.add_box(
            "/leg/thigh/shank/foot",
            dimensions=(0.09, 0.22, 0.05),
            color=(90, 90, 90),
            position=(0, -0.07, -SHANK_M),
        )
        self.sensor1 = sc.add_frame("/leg/sensor1", show_axes=False)
        pts, colors = cloud_points(np.zeros(1, dtype=wire.PARTICLE_DTYPE))
        self.cloud = sc.add_point_cloud(
            "/leg/sensor1/particles", pts, colors, point_size=0.014, point_shape="circle"
        )
        self.label = sc.add_label("/leg/label", "–", position=(0.12, 0.0, 0.12))

    # --- feeding (event loop) -------------------------------------------------------------------

    def offer(self, frame: Any = None, particles: np.ndarray | None = None) -> None:
        """Keep the newest frame / particle cloud for the next update (older ones are simply replaced)."""
        with self._lock:
            if frame is not None:
                self._frame = frame
            if particles is not None:
                self._particles = particles
        self._wake.set()

    # --- the update thread ----------------------------------------------------------------------

    def _run(self) -> None:
        period = 1.0 / MAX_RATE_HZ
        next_t = 0.0
        while not self._closed.is_set():
            self._wake.wait(timeout=0.5)
            self._wake.clear()
            if self._closed.is_set():
                return
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            with self._lock:
                frame, particles = self._frame, self._particles
                self._frame = self._particles = None
            if frame is None and particles is None:
                continue
            next_t = time.monotonic() + period
            if not self.server.get_clients():
                self._track_reference(frame)
                continue  # nobody is looking: only keep the reference axis up to date
            t0 = time.thread_time()
            try:
                self._apply(frame, particles)
            except Exception:
                log.exception("updating the 3-D scene of session %s failed", self.session_id)
            self.cpu_s += time.thread_time() - t0
            self.updates += 1

    def _track_reference(self, frame: Any) -> None:
        if frame is None:
            return
        bias = float(frame["zero_pose_bias_deg"])
        converged = bool(int(frame["flags"]) & wire.FLAG_CONVERGED)
        q1, j1 = np.asarray(frame["q1"], float), _unit(np.asarray(frame["j1"], float))
        if j1 is None or _unit(q1) is None:
            return
        if self._u1 is None and not converged:
            self._u1 = quat_to_matrix(q1).T @ UP  # provisional, until the axis has converged
            return
        if (converged and self._bias is None) or (self._bias is not None and bias != self._bias):
            self._u1 = quat_to_matrix(q1).T @ UP
            self._bias = bias

    def _apply(self, frame: Any, particles: np.ndarray | None) -> None:
        self._track_reference(frame)
        pose = leg_pose(frame, self._u1) if frame is not None and self._u1 is not None else None
        with self.server.atomic():
            if pose is not None:
                self.thigh.wxyz = pose.thigh_wxyz
                self.shank.wxyz = pose.shank_wxyz
                self.imu1.wxyz = pose.imu1_wxyz
                self.imu2.wxyz = pose.imu2_wxyz
                self.sensor1.wxyz = pose.sensor1_wxyz
                self.label.text = f"{pose.angle_deg:.0f}°"
            if particles is not None and len(particles):
                pts, colors = cloud_points(particles)
                self.cloud.points = pts
                self.cloud.colors = colors

    def stats(self) -> dict[str, Any]:
        return {
            "port": self.port,
            "updates": self.updates,
            "cpu_s": self.cpu_s,
            "clients": len(self.server.get_clients()),
        }

    def close(self) -> None:
        self._closed.set()
        self._wake.set()
        self._thread.join(timeout=5)
        self.server.stop()


class SceneManager:
    """The live scenes, by session id. Lives on the event loop; creating a scene runs in a thread."""

    def __init__(self, hub: Hub, *, is_live: Any, queue_len: int = 64) -> None:
        self.hub = hub
        self.is_live = is_live
        self.queue_len = queue_len
        self._scenes: dict[int, LegScene] = {}
        self._tasks: dict[int, asyncio.Task[None]] = {}
        self._creating: dict[int, asyncio.Future[LegScene | None]] = {}

    def get(self, session_id: int) -> LegScene | None:
        return self._scenes.get(session_id)

    def ids(self) -> list[int]:
        return list(self._scenes)

    async def ensure(self, session_id: int) -> LegScene | None:
        """The session's scene, created now if the session is live; ``None`` if it is not."""
        scene = self._scenes.get(session_id)
        if scene is not None:
            return scene
        pending = self._creating.get(session_id)
        if pending is not None:
            return await asyncio.shield(pending)
        if not self.is_live(session_id):
            return None
        fut: asyncio.Future[LegScene | None] = asyncio.get_running_loop().create_future()
        self._creating[session_id] = fut
        try:
            scene = await asyncio.to_thread(LegScene, session_id)
            viewer = self.hub.subscribe(session_id, maxlen=self.queue_len)
            if not self.is_live(session_id):  # it ended while the server started
                self.hub.unsubscribe(session_id, viewer)
                await asyncio.to_thread(scene.close)
                scene = None
            else:
                self._scenes[session_id] = scene
                self._tasks[session_id] = asyncio.create_task(self._feed(session_id, scene, viewer))
                log.info("3-D scene of session %s on 127.0.0.1:%s", session_id, scene.port)
            fut.set_result(scene)
            return scene
        except BaseException as err:
            fut.set_exception(err)
            fut.exception()  # retrieved: waiters get it through their own await
            raise
        finally:
            del self._creating[session_id]

    async def _feed(self, session_id: int, scene: LegScene, viewer: Any) -> None:
        try:
            while True:
                try:
                    msg = await asyncio.wait_for(viewer.get(), timeout=LIVE_CHECK_S)
                except TimeoutError:
                    if not self.is_live(session_id):
                        return
                    continue
                if isinstance(msg, AnglesMessage) and msg.count:
                    rec = np.frombuffer(msg.raw, dtype=wire.FRAME_DTYPE)[-1]
                    scene.offer(frame=rec)
                elif isinstance(msg, ParticlesMessage):
                    scene.offer(particles=np.frombuffer(msg.raw, dtype=wire.PARTICLE_DTYPE))
                elif isinstance(msg, TextMessage) and msg.body.get("status") in ENDED:
                    return
        finally:
            self.hub.unsubscribe(session_id, viewer)
            self._scenes.pop(session_id, None)
            self._tasks.pop(session_id, None)
            await asyncio.to_thread(scene.close)
            log.info("3-D scene of session %s stopped", session_id)

    async def close(self) -> None:
        """Stop every scene (server shutdown)."""
        tasks = list(self._tasks.values())
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
