"""Meshcat animations of a robot for a static book: recorded once, played offline.

Animations are recorded into a meshcat :class:`~meshcat.animation.Animation` and exported
with ``static_html()``: one self-contained HTML page (viewer script inlined, meshes and key
frames as base64) that plays offline, from ``file://`` or inside the built book, with no
server. Pinocchio's ``MeshcatVisualizer`` loads the geometry and computes the placements;
each subsampled configuration is written into an animation frame instead of the live scene.
:mod:`i2f_tutorial.book` embeds the pages in a chapter (``book.embed``).

Sizes: the viewer script alone is about 0.85 MB. The PANDA's visual meshes add about
14 MB, its collision meshes about 0.2 MB, so ghost robots (and small animations) use
the collision meshes.
"""
from __future__ import annotations

import contextlib
import io
import re
from typing import TYPE_CHECKING, Iterator, Mapping, Sequence, Union

import numpy as np

from ._checks import as_batch

if TYPE_CHECKING:
    import meshcat

    from .robots import Robot

__all__ = ["meshcat_server", "animate", "GHOST_COLORS"]

#: A colour: an RGB triple with entries in [0, 1], or any matplotlib colour ("#2ca02c", "C1", "k").
Color = Union[str, Sequence[float]]

#: RGB colours given to ghost robots in order (matplotlib's tab10 without blue).
GHOST_COLORS: tuple[tuple[float, float, float], ...] = (
    (1.000, 0.498, 0.055),  # orange
    (0.173, 0.627, 0.173),  # green
    (0.839, 0.153, 0.157),  # red
    (0.580, 0.404, 0.741),  # purple
    (0.549, 0.337, 0.294),  # brown
    (0.890, 0.467, 0.761),  # pink
)

_MESHES = ("visual", "collision")
_SERVER_TIMEOUT_MS = 120_000


# --------------------------------------------------------------------------- server
@contextlib.contextmanager
def meshcat_server(quiet: bool = True) -> Iterator[meshcat.Visualizer]:
    """Start a private meshcat server and always shut it down.

    ``meshcat.Visualizer()`` launches a local zmq/websocket server process bound to
    127.0.0.1 (first free ports from 6000/7000). The server is terminated when the
    ``with`` block ends, also on exceptions, so no process is left behind.

    Args:
        quiet: hide the "You can open the visualizer ..." message.
    Yields:
        A ``meshcat.Visualizer`` connected to the server (``.window.server_proc`` is the
        server's ``subprocess.Popen``).
    """
    import meshcat
    import zmq

    out = io.StringIO() if quiet else None
    with contextlib.redirect_stdout(out) if quiet else contextlib.nullcontext():
        vis = meshcat.Visualizer()
    proc = vis.window.server_proc
    try:
        # A REQ socket blocks forever if the server dies mid-request: bound the wait.
        vis.window.zmq_socket.setsockopt(zmq.RCVTIMEO, _SERVER_TIMEOUT_MS)
        vis.window.zmq_socket.setsockopt(zmq.SNDTIMEO, _SERVER_TIMEOUT_MS)
        yield vis
    finally:
        with contextlib.suppress(Exception):
            vis.window.zmq_socket.close(linger=0)
        if proc is not None:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=5)
                except Exception:  # still alive: force it
                    proc.kill()
                    proc.wait(timeout=5)
            for pipe in (proc.stdout, proc.stderr):
                if pipe is not None:
                    with contextlib.suppress(Exception):
                        pipe.close()


# --------------------------------------------------------------------------- animation
def _node_name(label: str) -> str:
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(label)).strip("_")
    return name or "robot"


def _rgba(color: Color, opacity: float, what: str) -> np.ndarray:
    if isinstance(color, str):  # a matplotlib colour name, "#rrggbb", "C1", "0.45", ...
        from matplotlib.colors import to_rgb

        try:
            color = to_rgb(color)
        except ValueError as err:
            raise ValueError(f"{what} must be an RGB triple in [0, 1] or a matplotlib colour, got {color!r}") from err
    try:
        rgb = np.asarray(color, dtype=float).ravel()
    except (TypeError, ValueError) as err:
        raise ValueError(f"{what} must be an RGB triple with entries in [0, 1], got {color!r}") from err
    if rgb.shape not in ((3,), (4,)) or not np.all(np.isfinite(rgb)) or np.any((rgb < 0) | (rgb > 1)):
        raise ValueError(f"{what} must be an RGB triple with entries in [0, 1], got {color!r}")
    return np.array([rgb[0], rgb[1], rgb[2], opacity])


def _geometry(robot: Robot, mesh: str, what: str, rgba: np.ndarray | None = None):
    """The geometry model to draw for ``mesh``; a copy whose colour can be overridden."""
    if mesh not in _MESHES:
        raise ValueError(f"{what} must be one of {_MESHES}, got {mesh!r}")
    geom = robot.visual_model if mesh == "visual" else robot.collision_model
    if rgba is not None:
        geom = geom.copy()
        for obj in geom.geometryObjects:  # COLLADA meshes keep their own colours otherwise
            obj.overrideMaterial = True
    return geom


def _default_camera(model, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera (position, target) in world coordinates that frames every link of ``qs``."""
    import pinocchio as pin

    data = model.createData()
    pts = []
    for q in qs:
        pin.framesForwardKinematics(model, data, q)
        pts.extend(np.array(f.translation) for f in data.oMf)
    pts = np.array(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    target = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.3)
    direction = np.array([1.0, 0.75, 0.45])
    return target + 1.5 * radius * direction / np.linalg.norm(direction), target


def _check_camera(camera) -> tuple[np.ndarray, np.ndarray]:
    try:
        position, target = (np.asarray(v, dtype=float) for v in camera)
    except (TypeError, ValueError) as err:
        raise ValueError(f"camera must be (position, target), two 3-vectors in metres; got {camera!r}") from err
    if position.shape != (3,) or target.shape != (3,) or not np.all(np.isfinite([*position, *target])):
        raise ValueError(f"camera must be (position, target), two finite 3-vectors in metres; got {camera!r}")
    return position, target


def _set_camera(vis, position: np.ndarray, target: np.ndarray) -> None:
    """Look from ``position`` at ``target`` (world coordinates, z up, metres).

    meshcat 0.3's orbit controls always look at the origin, so the scene (robots, grid
    and axes) is shifted by ``-target`` and the camera placed at ``position - target``.
    """
    import meshcat.transformations as tf

    position, target = _check_camera((position, target))
    shift = tf.translation_matrix(-target)
    for node in ("/meshcat", "/Grid", "/Axes"):
        vis[node].set_transform(shift)
    d = position - target
    # the camera lives in a y-up frame rotated about x: world (x, y, z) -> (x, z, -y)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [float(d[0]), float(d[2]), float(-d[1])])


def animate(
    robot: Robot,
    q: np.ndarray,
    rate: float,
    *,
    ghosts: Mapping[str, np.ndarray] | None = None,
    mesh: str = "visual",
    ghost_mesh: str = "collision",
    fps: float = 15.0,
    ghost_colors: Sequence[Color] | None = None,
    ghost_opacity: float = 0.35,
    camera: tuple[Sequence[float], Sequence[float]] | None = None,
    loop: bool = True,
    visualizer: meshcat.Visualizer | None = None,
) -> str:
    """Record the robot following a joint trajectory as a self-contained HTML page.

    The trajectory is subsampled by an integer step to about ``fps`` frames per second
    and played back in real time (``rate / step`` frames per second). Ghosts are
    translucent, differently coloured copies of the same robot following other
    trajectories of the same length (e.g. a model's prediction); each appears in the
    viewer's scene tree as ``ghosts/<label>``.

    Args:
        robot: a :class:`~i2f_tutorial.robots.Robot` (anything with ``model``,
            ``visual_model`` and ``collision_model``).
        q: joint positions of the reduced model, shape ``(T, n)`` (rad / m), sampled at
            ``rate``.
        rate: sampling rate of ``q`` in Hz.
        ghosts: optional dict ``label -> (T, n)`` trajectories drawn as ghosts.
        mesh: ``"visual"`` (textured meshes, ~14 MB for the PANDA) or ``"collision"``
            (simplified meshes, ~0.2 MB) for the main robot.
        ghost_mesh: ``"collision"`` (default) or ``"visual"`` for the ghosts.
        fps: target frame rate of the animation, in (0, 60] Hz; each frame adds ~2 kB
            per 17 geometries (the PANDA's collision model) to the page.
        ghost_colors: optional colours, one per ghost: RGB triples in [0, 1] or matplotlib
            colours such as ``estimators.colors()["gip"]`` (default :data:`GHOST_COLORS`).
        ghost_opacity: opacity of the ghosts in (0, 1].
        camera: optional ``(position, target)`` in world coordinates (m); default frames
            the whole motion.
        loop: repeat the animation (otherwise it plays once; the viewer's "Animations"
            panel can replay it).
        visualizer: an existing ``meshcat.Visualizer`` to draw into (its scene is
            cleared); default: a private server from :func:`meshcat_server`.
    Returns:
        The HTML page as a string (see :func:`i2f_tutorial.book.embed`,
        :func:`~i2f_tutorial.book.save_html`, :func:`~i2f_tutorial.book.size_mb`).
    Raises:
        ValueError: wrong shapes, DoF mismatch, NaN/inf, bad ``rate``/``fps``/``mesh``.
    """
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer

    model = robot.model
    nq = int(model.nq)
    q, _ = as_batch("q", q, nq)
    T = q.shape[0]
    if not (np.isscalar(rate) and np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be a positive sampling rate in Hz, got {rate!r}")
    if not (np.isscalar(fps) and np.isfinite(fps) and 0 < fps <= 60):
        raise ValueError(f"fps must be a frame rate in (0, 60] Hz, got {fps!r}")
    if not (np.isscalar(ghost_opacity) and 0 < ghost_opacity <= 1):
        raise ValueError(f"ghost_opacity must be in (0, 1], got {ghost_opacity!r}")
    ghosts = {} if ghosts is None else ghosts
    if not isinstance(ghosts, Mapping):
        raise TypeError(f"ghosts must be a dict label -> (T, {nq}) array, got {type(ghosts).__name__}")
    colors = GHOST_COLORS if ghost_colors is None else list(ghost_colors)
    if len(colors) < len(ghosts):
        raise ValueError(f"ghost_colors has {len(colors)} colours for {len(ghosts)} ghosts")
    ghost_list = []
    for i, (label, qg) in enumerate(ghosts.items()):
        qg, _ = as_batch(f"ghosts[{label!r}]", qg, nq)
        if qg.shape != q.shape:
            raise ValueError(f"ghosts[{label!r}] must have the shape of q, ({T}, {nq}); got {qg.shape}")
        name = _node_name(label)
        if any(name == g[0] for g in ghost_list):
            raise ValueError(f"ghost labels must stay distinct as meshcat node names; {label!r} clashes")
        ghost_list.append((name, qg, _rgba(colors[i], ghost_opacity, f"ghost_colors[{i}]")))
    main_geom = _geometry(robot, mesh, "mesh")
    _geometry(robot, ghost_mesh, "ghost_mesh")  # validate even without ghosts
    if camera is not None:
        camera = _check_camera(camera)

    step = max(1, int(round(rate / fps)))
    idx = np.arange(0, T, step)
    frame_rate = float(rate) / step

    def record(vis) -> str:
        vis.delete()
        root = _node_name(getattr(robot, "name", "robot"))
        drawn = []
        main = MeshcatVisualizer(model, None, main_geom)
        main.initViewer(viewer=vis)
        main.loadViewerModel(rootNodeName=root)
        drawn.append((main, q))
        for name, qg, rgba in ghost_list:
            mv = MeshcatVisualizer(model, None, _geometry(robot, ghost_mesh, "ghost_mesh", rgba))
            mv.initViewer(viewer=vis)
            mv.loadViewerModel(rootNodeName=f"ghosts/{name}", visual_color=list(rgba))
            drawn.append((mv, qg))
        for mv, traj in drawn:  # initial pose, also shown before the animation starts
            mv.display(traj[0])
        view = _default_camera(model, q[idx[:: max(1, len(idx) // 20)]]) if camera is None else camera
        _set_camera(vis, *view)

        anim = Animation(default_framerate=frame_rate)
        for frame, t in enumerate(idx):
            with anim.at_frame(vis, frame) as f:
                for mv, traj in drawn:  # placements go into the frame, not the live scene
                    mv.viewer = f
                    mv.display(traj[t])
        for mv, _ in drawn:
            mv.viewer = vis
        vis.set_animation(anim, play=True, repetitions=10**6 if loop else 1)
        return vis.static_html()

    if visualizer is not None:
        return record(visualizer)
    with meshcat_server() as vis:
        return record(vis)
