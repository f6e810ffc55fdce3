"""Renderers over state snapshots: a 3-D team view and a video writer.

Plotting is an optional dependency (the ``viz`` extra); matplotlib and imageio
are imported inside the functions that need them, so ``import quadformation``
never pulls them in.

The ``rgb_array`` renderer draws into a :class:`matplotlib.figure.Figure` with
its own Agg canvas and never touches pyplot's global state, so many envs can
render side by side (threads or processes). Only ``human`` mode uses pyplot, to
open a window; without a display it logs once and renders offscreen.

What the image shows (world frame, z up, metres):

* each drone as a filled marker, with a short line along its thrust axis
  ``(cφ sθ cψ + sφ sψ, cφ sθ sψ − sφ cψ, cφ cθ)`` from the paper's (2);
* the communication graph's undirected edges as thin grey lines;
* the formation slots ``p_ref(t) + Δ_i − mean(Δ)`` as hollow markers;
* the leader reference point and its path over ``[t − 5 s, t + 5 s]`` (clipped
  at ``t = 0``), dashed;
* the team centroid (mean of the drones' positions), which tracks the reference;
* each drone's recent trail (the last ``trail_length`` updates);
* the time in the title and a legend beside the axes.

By default the view follows the team: each frame's axes hold that frame's
drones, reference and slots. A video should not rescale from frame to frame:
:func:`view_limits` gives axes that hold a whole recorded rollout, and
``TeamRenderer(..., limits=...)`` keeps them fixed (:func:`render_frames` does
both, for ``quadformation render``).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._types import ATT, POS, STATE_DIM
from ..task.metrics import thrust_axes

if TYPE_CHECKING:
    from ..scenario import Scenario

__all__ = [
    "RENDER_MODES",
    "VIDEO_SUFFIXES",
    "TeamRenderer",
    "render_frames",
    "thrust_axes",
    "view_limits",
    "write_video",
]

logger = logging.getLogger("quadformation.studies.render")

RENDER_MODES = ("rgb_array", "human")
VIDEO_SUFFIXES = (".gif", ".mp4")
_VIZ_HINT = "rendering needs the 'viz' extra: pip install 'quadformation[viz]'"

_MIN_SPAN = 4.0  # m, smallest edge of the view cube
_PATH_WINDOW = 5.0  # s, reference path drawn over t ± this
_PATH_SAMPLES = 101
_THRUST_LINE = 0.6  # m, drawn length of the thrust axis
_DPI = 100
_LEGEND_AGENTS = 8  # up to this many agents, one legend entry per drone
_AXES_WIDTH = 0.72  # fraction of the figure width left of the legend


def _import_matplotlib() -> Any:
    try:
        import matplotlib
    except ImportError as exc:
        raise ImportError(_VIZ_HINT) from exc
    return matplotlib


def _import_imageio() -> Any:
    try:
        import imageio.v2 as iio
    except ImportError as exc:
        raise ImportError(_VIZ_HINT) from exc
    return iio


def _segments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairs of points ``a[k] -> b[k]`` as one polyline with NaN breaks, ``(3K, 3)``."""
    out = np.full((a.shape[0], 3, 3), np.nan)
    out[:, 0] = a
    out[:, 1] = b
    return out.reshape(-1, 3)


def _is_interactive_backend(backend: str) -> bool:
    name = backend.lower()
    try:
        from matplotlib.backends import BackendFilter, backend_registry
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup

        return name not in {b.lower() for b in rcsetup.non_interactive_bk}
    non_interactive = backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE)
    # module://matplotlib_inline... and other third-party backends draw inline, not
    # in a window; treat only the builtin GUI backends as interactive.
    return name not in non_interactive and not name.startswith("module://")


class TeamRenderer:
    """3-D view of one env's team: drones, thrust axes, graph, slots, reference, trails.

    Args:
        scenario: the :class:`~quadformation.scenario.Scenario` being flown
            (offsets, topology edges and the reference trajectory are read from it).
        mode: ``"rgb_array"`` (``render`` returns an image) or ``"human"`` (a
            window; offscreen, with one log message, when there is no display).
        width, height: image size in pixels.
        trail_length: number of past :meth:`update` positions kept per drone.
        limits: ``(low, high)`` corners (m) of fixed axes, e.g. from
            :func:`view_limits`; None (default) lets the view follow the team.

    Call :meth:`update` with each new state, then :meth:`render`. One figure is
    created on the first render and reused; its artists are updated in place.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        mode: str,
        width: int = 640,
        height: int = 480,
        trail_length: int = 150,
        limits: tuple[Any, Any] | None = None,
    ) -> None:
        if mode not in RENDER_MODES:
            raise ValueError(f"mode={mode!r} is not one of {list(RENDER_MODES)}")
        for name, value, low in (("width", width, 16), ("height", height, 16)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise ValueError(f"{name}={value!r}: expected a whole number >= {low}")
        if (
            isinstance(trail_length, bool)
            or not isinstance(trail_length, int | np.integer)
            or trail_length < 0
        ):
            raise ValueError(f"trail_length={trail_length!r}: expected a whole number >= 0")
        self.limits = _check_limits(limits)
        self.scenario = scenario
        self.mode = mode
        self.width = int(width)
        self.height = int(height)
        self.trail_length = int(trail_length)
        self._n = scenario.n_agents
        offsets = np.asarray(scenario.offsets, dtype=np.float64)
        self._slot_offsets = offsets - offsets.mean(axis=0)
        self._edges = np.asarray(scenario.topology.edges(), dtype=np.int64).reshape(-1, 2)
        self._trail: deque[np.ndarray] = deque(maxlen=max(self.trail_length, 1))
        self._x: np.ndarray | None = None
        self._t = 0.0
        self._fig: Any = None
        self._canvas: Any = None
        self._artists: dict[str, Any] = {}
        self._window = False  # True when human mode has a real window
        self._warned_headless = False
        self._closed = False

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the trails and the last state."""
        self._trail.clear()
        self._x = None
        self._t = 0.0

    def update(self, x: np.ndarray, t: float) -> None:
        """Record the plant state ``x`` (n, 12) of one env at time ``t`` (s)."""
        arr = np.asarray(x, dtype=np.float64)
        if arr.shape != (self._n, STATE_DIM):
            raise ValueError(
                f"x: expected shape ({self._n}, {STATE_DIM}) (one env's state), got {arr.shape}"
            )
        self._x = arr.copy()
        self._t = float(t)
        if self.trail_length > 0:
            self._trail.append(self._x[:, POS].copy())

    # --------------------------------------------------------------- drawing
    def render(self) -> np.ndarray | None:
        """Draw the last state. ``rgb_array``: ``(height, width, 3)`` uint8; ``human``: None."""
        if self._closed:
            raise RuntimeError("render() called after close()")
        if self._fig is None:
            self._make_figure()
        self._draw_content()
        if self.mode == "human":
            if self._window:
                import matplotlib.pyplot as plt

                self._fig.canvas.draw_idle()
                plt.pause(0.001)
            else:
                self._canvas.draw()
            return None
        self._canvas.draw()
        return self._to_rgb()

    def close(self) -> None:
        """Release the figure (and window). Safe to call more than once."""
        if self._fig is not None:
            if self._window:
                import matplotlib.pyplot as plt

                plt.close(self._fig)
            self._fig = None
            self._canvas = None
            self._artists = {}
        self._closed = True

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: modules may already be gone
            pass

    # -------------------------------------------------------------- internals
    def _make_figure(self) -> None:
        _import_matplotlib()
        size = (self.width / _DPI, self.height / _DPI)
        if self.mode == "human":
            import matplotlib.pyplot as plt

            if _is_interactive_backend(plt.get_backend()):
                plt.ion()
                self._fig = plt.figure(figsize=size, dpi=_DPI)
                self._canvas = self._fig.canvas
                self._window = True
            elif not self._warned_headless:
                logger.warning(
                    "no display available (matplotlib backend %r is non-interactive); "
                    "human mode renders offscreen",
                    plt.get_backend(),
                )
                self._warned_headless = True
        if self._fig is None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self._fig = Figure(figsize=size, dpi=_DPI)
            self._canvas = FigureCanvasAgg(self._fig)
        ax = self._fig.add_axes((0.0, 0.02, _AXES_WIDTH, 0.9), projection="3d")
        if self.limits is None:
            ax.set_box_aspect((1.0, 1.0, 1.0), zoom=0.95)
        else:
            # Fixed axes: one metre is as long on every axis.
            lo, hi = self.limits
            ax.set_box_aspect(tuple(hi - lo), zoom=0.95)
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.view_init(elev=25.0, azim=-60.0)
        colors = [f"C{i % 10}" for i in range(self._n)]
        empty = np.empty(0)
        a: dict[str, Any] = {"ax": ax}
        (a["path"],) = ax.plot(
            empty,
            empty,
            empty,
            "--",
            color="0.35",
            lw=1.0,
            label=f"reference, t ± {_PATH_WINDOW:g} s",
        )
        (a["ref"],) = ax.plot(
            empty, empty, empty, "*", color="k", ms=11, ls="none", label="leader reference"
        )
        (a["centroid"],) = ax.plot(
            empty, empty, empty, "P", color="k", mfc="w", ms=9, mew=1.5, ls="none",
            label="team centroid",
        )  # fmt: skip
        (a["slots"],) = ax.plot(
            empty, empty, empty, "o", mfc="none", mec="0.3", ms=9, mew=1.2, ls="none",
            label="formation slot",
        )  # fmt: skip
        (a["edges"],) = ax.plot(
            empty, empty, empty, "-", color="0.55", lw=0.8, label="communication link"
        )
        a["trails"] = [
            ax.plot(empty, empty, empty, "-", color=c, lw=1.0, alpha=0.6)[0] for c in colors
        ]
        a["thrust"] = [ax.plot(empty, empty, empty, "-", color=c, lw=2.0)[0] for c in colors]
        a["drones"] = [
            ax.plot(empty, empty, empty, "o", color=c, ms=7, ls="none", label=f"drone_{i}")[0]
            for i, c in enumerate(colors)
        ]
        a["title"] = ax.set_title("")
        self._artists = a
        self._legend(a)

    def _legend(self, a: dict[str, Any]) -> None:
        """Legend right of the axes: the drones (one entry each for a small team,
        else one entry), then centroid, reference, its path, slots and links."""
        from matplotlib.lines import Line2D

        if self._n <= _LEGEND_AGENTS:
            drones = list(a["drones"])
        else:
            drones = [
                Line2D([], [], marker="o", color="0.4", ls="none", ms=7,
                       label=f"drones (n = {self._n}, one colour each)")
            ]  # fmt: skip
        handles = [*drones, a["centroid"], a["ref"], a["path"], a["slots"], a["edges"]]
        self._fig.legend(
            handles=handles,
            labels=[h.get_label() for h in handles],
            loc="center left",
            bbox_to_anchor=(_AXES_WIDTH + 0.04, 0.5),
            fontsize=7,
            frameon=False,
        )

    def _draw_content(self) -> None:
        a = self._artists
        t = self._t
        ref_pos = np.asarray(self.scenario.reference(np.asarray(t))[0], dtype=np.float64)
        times = np.linspace(max(t - _PATH_WINDOW, 0.0), t + _PATH_WINDOW, _PATH_SAMPLES)
        path = np.asarray(self.scenario.reference(times)[0], dtype=np.float64)
        slots = ref_pos + self._slot_offsets

        if self._x is not None:
            pos = self._x[:, POS]
            pts = np.vstack([pos, ref_pos[None]])
        else:
            pos = np.empty((0, 3))
            pts = ref_pos[None]
        if self.limits is not None:
            lo, hi = self.limits
            half = 0.5 * float(np.max(hi - lo))
        else:
            # View cube: centred on the mean of drones and reference, holding drones,
            # reference and slots, never smaller than _MIN_SPAN.
            centre = pts.mean(axis=0)
            reach = np.abs(np.vstack([pts, slots]) - centre).max()
            half = max(_MIN_SPAN / 2.0, 1.15 * reach + 0.5)
            lo, hi = centre - half, centre + half

        def clip(p: np.ndarray) -> np.ndarray:
            # 3-D lines are not clipped to the axes box; hide what lies outside.
            p = np.array(p, dtype=np.float64)
            p[np.any((p < lo) | (p > hi), axis=-1)] = np.nan
            return p

        ax = a["ax"]
        if self.limits is None:
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
        _set(a["path"], clip(path))
        _set(a["ref"], ref_pos[None])
        _set(a["slots"], slots)

        if self._x is not None:
            # Long enough to read at any zoom: at least _THRUST_LINE, else 8 % of the cube.
            tips = pos + max(_THRUST_LINE, 0.16 * half) * thrust_axes(self._x[:, ATT])
            if self._edges.shape[0]:
                _set(a["edges"], _segments(pos[self._edges[:, 0]], pos[self._edges[:, 1]]))
            else:
                _set(a["edges"], np.empty((0, 3)))
            trail = clip(np.stack(self._trail, axis=1)) if self._trail else None
            _set(a["centroid"], clip(pos.mean(axis=0, keepdims=True)))
            for i in range(self._n):
                _set(a["drones"][i], pos[i : i + 1])
                _set(a["thrust"][i], np.stack([pos[i], tips[i]]))
                _set(a["trails"][i], trail[i] if trail is not None else np.empty((0, 3)))
        else:
            for art in (a["edges"], a["centroid"], *a["drones"], *a["thrust"], *a["trails"]):
                _set(art, np.empty((0, 3)))
        a["title"].set_text(f"{self.scenario.name}   t = {t:6.2f} s")

    def _to_rgb(self) -> np.ndarray:
        img = np.asarray(self._canvas.buffer_rgba())[..., :3]
        h, w = img.shape[:2]
        if (h, w) != (self.height, self.width):
            # figsize·dpi may round to one pixel off; crop or pad with white.
            out = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
            hh, ww = min(h, self.height), min(w, self.width)
            out[:hh, :ww] = img[:hh, :ww]
            return out
        return np.ascontiguousarray(img, dtype=np.uint8)


def _set(line: Any, pts: np.ndarray) -> None:
    line.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])


def _check_limits(limits: Any) -> tuple[np.ndarray, np.ndarray] | None:
    if limits is None:
        return None
    try:
        lo, hi = (np.asarray(c, dtype=np.float64) for c in limits)
    except (TypeError, ValueError):
        lo = hi = np.full(0, np.nan)
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo) & np.isfinite(hi)):
        raise ValueError(f"limits={limits!r}: expected (low, high), two finite 3-vectors (m)")
    if np.any(hi <= lo):
        raise ValueError(f"limits={limits!r}: every high must exceed its low")
    return lo.copy(), hi.copy()


def view_limits(
    scenario: Scenario, positions: np.ndarray, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Axes corners ``(low, high)`` (m) that hold a whole rollout.

    Args:
        scenario: the scenario flown (its reference and formation slots are included).
        positions: ``(T, n, 3)`` drone positions over the rollout (non-finite
            samples are ignored).
        times: ``(T,)`` times (s) of those samples.

    The box holds every drone position, the reference over ``[t_0, t_end]`` and the
    slots around it, with a 10 % margin (at least 0.5 m); no axis is shorter than
    4 m or than half the longest.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    t = t[np.isfinite(t)]
    t0, t1 = (float(t.min()), float(t.max())) if t.size else (0.0, 0.0)
    samples = np.linspace(t0, t1, max(_PATH_SAMPLES, int(t1 - t0) * 10 + 1))
    ref = np.asarray(scenario.reference(samples)[0], dtype=np.float64).reshape(-1, 3)
    offsets = np.asarray(scenario.offsets, dtype=np.float64)
    slots = (ref[:, None, :] + (offsets - offsets.mean(axis=0))[None]).reshape(-1, 3)
    pts = np.vstack([pos, ref, slots])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = np.maximum(0.1 * (hi - lo), 0.5)
    lo, hi = lo - pad, hi + pad
    # Widen short axes (never narrower than half the longest, nor than _MIN_SPAN), so
    # a flat rollout does not draw as a thin slab; one metre stays one metre.
    span = max(_MIN_SPAN, 0.5 * float(np.max(hi - lo)))
    short = (hi - lo) < span
    mid = 0.5 * (lo + hi)
    lo = np.where(short, mid - span / 2.0, lo)
    hi = np.where(short, mid + span / 2.0, hi)
    return lo, hi


def render_frames(
    scenario: Scenario,
    states: np.ndarray,
    times: np.ndarray,
    *,
    every: int = 1,
    width: int = 640,
    height: int = 480,
    trail_length: int = 150,
) -> list[np.ndarray]:
    """Frames of a recorded rollout, on axes fixed over the whole of it.

    Args:
        scenario: the scenario flown.
        states: ``(T, n, 12)`` plant states, one per control period.
        times: ``(T,)`` their times (s).
        every: draw every ``every``-th state (all of them feed the trails).
        width, height, trail_length: as for :class:`TeamRenderer`.

    Returns:
        ``(height, width, 3)`` uint8 images, for :func:`write_video`.
    """
    x = np.asarray(states, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (scenario.n_agents, STATE_DIM) or t.shape != x.shape[:1]:
        raise ValueError(
            f"states {x.shape} and times {t.shape}: expected (T, {scenario.n_agents}, "
            f"{STATE_DIM}) and (T,)"
        )
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise ValueError(f"every={every!r}: expected a whole number >= 1")
    limits = view_limits(scenario, x[:, :, POS], t)
    r = TeamRenderer(
        scenario, mode="rgb_array", width=width, height=height,
        trail_length=trail_length, limits=limits,
    )  # fmt: skip
    frames = []
    try:
        for k in range(x.shape[0]):
            r.update(x[k], float(t[k]))
            if k % every == 0:
                frames.append(r.render())
    finally:
        r.close()
    return frames


# ------------------------------------------------------------------- video
def _check_frame(frame: Any, k: int) -> np.ndarray:
    arr = np.asarray(frame)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise ValueError(
            f"frames[{k}]: expected a (height, width, 3) uint8 image, "
            f"got shape {arr.shape} dtype {arr.dtype}"
        )
    return arr[..., :3]


def write_video(frames: Iterable[np.ndarray], path: str | Path, *, fps: int = 25) -> Path:
    """Write RGB frames to ``path`` as an animated GIF or an H.264 MP4.

    Args:
        frames: ``(height, width, 3)`` uint8 images, all the same size (an alpha
            channel, if any, is dropped).
        path: output file; its suffix picks the format (``.gif`` via Pillow,
            ``.mp4`` via imageio-ffmpeg with libx264 and yuv420p). Parent
            directories are created.
        fps: frames per second, >= 1.

    Returns:
        The path written, as a :class:`~pathlib.Path`.

    MP4 frames with an odd width or height are padded by one edge pixel, since
    yuv420p needs even sizes. Pillow merges identical consecutive GIF frames.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(
            f"path={str(path)!r}: suffix {suffix!r} is not one of {list(VIDEO_SUFFIXES)}"
        )
    if isinstance(fps, bool) or not isinstance(fps, int | np.integer) or fps < 1:
        raise ValueError(f"fps={fps!r}: expected a whole number >= 1")
    iio = _import_imageio()
    path.parent.mkdir(parents=True, exist_ok=True)
    shape: tuple[int, ...] | None = None

    def checked() -> Iterable[np.ndarray]:
        nonlocal shape
        for k, frame in enumerate(frames):
            arr = _check_frame(frame, k)
            if shape is None:
                shape = arr.shape
            elif arr.shape != shape:
                raise ValueError(f"frames[{k}]: shape {arr.shape} differs from frames[0] {shape}")
            yield arr

    if suffix == ".gif":
        stack = list(checked())
        if not stack:
            raise ValueError("frames: expected at least one frame, got none")
        # Pillow plugin: duration per frame in ms; loop=0 loops forever.
        iio.mimwrite(path, stack, format="GIF", duration=1000.0 / fps, loop=0)
        return path

    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError as exc:
        raise ImportError(_VIZ_HINT) from exc
    writer = None
    try:
        for arr in checked():
            h, w = arr.shape[:2]
            if h % 2 or w % 2:
                arr = np.pad(arr, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
            if writer is None:
                writer = iio.get_writer(
                    path,
                    format="FFMPEG",
                    mode="I",
                    fps=fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    macro_block_size=1,  # sizes are already even; do not rescale
                )
            writer.append_data(arr)
    finally:
        if writer is not None:
            writer.close()
    if writer is None:
        raise ValueError("frames: expected at least one frame, got none")
    return path


def follow(renderer: TeamRenderer | None, scenario: Any, mode: str, state: Any) -> TeamRenderer:
    """Feed env 0 of a world state to ``renderer`` (made on first use), as the envs do.

    The trails restart when the state is fresh from a reset (step count 0).
    """
    if renderer is None:
        renderer = TeamRenderer(scenario, mode=mode)
    if state.steps[0] == 0:
        renderer.reset()
    renderer.update(state.x[0], float(state.t[0]))
    return renderer
