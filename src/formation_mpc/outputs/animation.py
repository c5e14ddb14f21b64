"""Animation of a run: robots, payload, predicted horizons, references, a clock.

Two views side by side: the whole path (left) and a window that follows the
formation (right). The follow view shows each robot as an oriented footprint,
the payload as the polygon of the robots shaded by how far the formation is
from its shape, each robot's predicted horizon and its current reference
point, and the clock.

Frames are rendered by updating the same artists on one Agg canvas and
grabbing its pixels, so a frame costs one canvas draw. GIF files are written
with Pillow; MP4 needs an ffmpeg writer (``ffmpeg`` on the ``PATH``, or the
``imageio-ffmpeg`` package).

Import this module only when an animation is asked for: it needs matplotlib
and pillow (the ``plot`` extra).
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.outputs.plots import (
    STRATEGY_TITLES,
    new_figure,
    payload_outline,
    require_matplotlib,
    robot_color,
    write_bytes_atomic,
)

if TYPE_CHECKING:  # pragma: no cover
    from formation_mpc.sim.simulation import RunLog
    from formation_mpc.world.scenarios import Scenario

ANIMATION_FORMATS = ("gif", "mp4")


def frame_stride(dt_s: float, frame_dt_s: float) -> int:
    """Control steps per frame: ``frame_dt_s / dt_s`` rounded, at least 1."""
    if not np.isfinite(frame_dt_s) or frame_dt_s <= 0:
        raise InputError(f"frame_dt_s: expected a positive time between frames (s), got {frame_dt_s}")
    return max(1, int(round(frame_dt_s / dt_s)))


def frame_indices(n_states: int, dt_s: float, frame_dt_s: float = 0.1) -> np.ndarray:
    """Indices of the logged states shown as frames: ``0, stride, 2 stride, ...``.

    Parameters
    ----------
    n_states : int
        Number of logged states (``len(log.t)``).
    dt_s : float
        Control step (s).
    frame_dt_s : float
        Simulated time between frames (s); rounded to a whole number of steps.
    """
    return np.arange(0, n_states, frame_stride(dt_s, frame_dt_s))


def footprint(x: float, y: float, theta: float, length_m: float, width_m: float) -> np.ndarray:
    """Corners (5, 2) of a robot's footprint in m: a rectangle with a pointed nose.

    The nose points along the heading ``theta`` (rad) from the centre ``(x, y)``.
    """
    half_l, half_w = 0.5 * length_m, 0.5 * width_m
    body = np.array([
        [-half_l, -half_w], [0.5 * half_l, -half_w], [half_l, 0.0], [0.5 * half_l, half_w], [-half_l, half_w],
    ])
    c, s = np.cos(theta), np.sin(theta)
    return body @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def max_side_deviation(log: RunLog, scenario: Scenario) -> np.ndarray:
    """Largest ``| d_ij - nominal_ij |`` over the side pairs at each logged state (m)."""
    from formation_mpc.sim.metrics import formation_deviation

    return np.max(formation_deviation(log.states[:, :, :2], scenario.formation), axis=1)


class FormationAnimator:
    """Draws one frame of a run at a time on a reused figure, by blitting.

    Everything that does not move (axes, ticks, the whole-path view's paths,
    the colour bar) is drawn once and cached; a frame restores that picture
    and draws only the moving artists. The follow view has fixed limits in
    coordinates relative to the formation centroid; its artists keep world
    coordinates (m) as data and are drawn through a shared translation.

    Parameters
    ----------
    scenario, log : Scenario, RunLog
        The run.
    view_m : float
        Side of the square window that follows the formation (m).
    deviation_scale_m : float
        Formation deviation (m) shown in the strongest colour of the payload.
    footprint_length_m, footprint_width_m : float, optional
        Size of a robot's footprint (m); by default ``1.6 r`` by ``1.2 r`` of
        its body radius ``r``, so the footprint fits inside the body's disc,
        which is drawn to scale around it.
    width_in, height_in, dpi : float
        Figure size (inches) and resolution (dots per inch); the defaults give
        960 x 420 px.
    """

    def __init__(
        self,
        scenario: Scenario,
        log: RunLog,
        view_m: float = 3.0,
        deviation_scale_m: float = 0.25,
        footprint_length_m: float | None = None,
        footprint_width_m: float | None = None,
        width_in: float = 12.0,
        height_in: float = 5.25,
        dpi: float = 80.0,
    ) -> None:
        require_matplotlib()
        from matplotlib import colormaps
        from matplotlib.colors import Normalize
        from matplotlib.transforms import Affine2D

        if log.states.shape[0] < 1:
            raise InputError("animation: the run has no states")
        if not view_m > 0:
            raise InputError(f"animation: view_m must be a positive width (m), got {view_m}")
        self.scenario = scenario
        self.log = log
        self.view_m = float(view_m)
        self.deviation = max_side_deviation(log, scenario)
        self.outline = payload_outline(scenario.formation)
        self.cmap = colormaps["RdYlGn_r"]
        self.norm = Normalize(0.0, float(deviation_scale_m))

        fig = new_figure(width_in, height_in, dpi)
        self.fig = fig
        overview, follow = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.25, 1.0]})
        self.overview, self.follow = overview, follow
        name = STRATEGY_TITLES.get(scenario.settings.strategy.name, scenario.settings.strategy.name)
        fig.suptitle(f"{name}, {scenario.name} path", fontsize="large")
        self.shift = Affine2D()
        moving = self.shift + follow.transData
        self.dynamic: list = []
        self._build_overview()
        self._build_follow_paths(moving)
        self._build_robots(moving, footprint_length_m, footprint_width_m)
        self._finish_layout()

    def _animated(self, artist: Any) -> Any:
        """Mark ``artist`` as one that moves: drawn every frame, in the order they were made."""
        artist.set_animated(True)
        self.dynamic.append(artist)
        return artist

    def _build_overview(self) -> None:
        """The whole-path view: static paths, moving trails, payload and the follow window."""
        from matplotlib.patches import Polygon, Rectangle

        overview, scenario, log = self.overview, self.scenario, self.log
        n = log.states.shape[1]
        centre = scenario.centerline
        overview.plot(centre.x, centre.y, color="0.15", lw=1.0, ls=(0, (6, 2, 1, 2)), label="centerline")
        for i, track in enumerate(scenario.tracks):
            overview.plot(track.path.x, track.path.y, color=robot_color(i), lw=0.8, ls="--", alpha=0.5,
                          label="offset paths" if i == 0 else None)
        all_xy = np.concatenate([centre.points, log.states[:, :, :2].reshape(-1, 2)])
        low, high = all_xy.min(axis=0), all_xy.max(axis=0)
        mid, half = 0.5 * (low + high), 0.5 * float(np.max(high - low)) * 1.05 + 0.5
        overview.set_xlim(mid[0] - half, mid[0] + half)
        overview.set_ylim(mid[1] - half, mid[1] + half)
        overview.set_title("whole path", fontsize="medium")
        overview.set_xlabel("x (m)")
        overview.set_ylabel("y (m)")
        overview.legend(loc="upper left", fontsize="x-small", framealpha=0.85)
        self.overview_trails = [
            self._animated(overview.plot([], [], color=robot_color(i), lw=1.2)[0]) for i in range(n)
        ]
        self.overview_payload = self._animated(Polygon(
            np.zeros((len(self.outline), 2)), closed=True, zorder=4, facecolor="0.5", edgecolor="0.1", lw=0.6,
        ))
        overview.add_patch(self.overview_payload)
        self.window = self._animated(Rectangle((0, 0), self.view_m, self.view_m, fill=False, ec="0.3", lw=0.8,
                                               ls=":"))
        overview.add_patch(self.window)

    def _build_follow_paths(self, moving: Any) -> None:
        """The follow view's frame, paths, trails and payload: fixed limits relative to the centroid,
        world data drawn through ``moving`` (the shift, then the axes' data transform)."""
        from matplotlib.patches import Polygon

        follow, scenario = self.follow, self.scenario
        n = self.log.states.shape[1]
        half = 0.5 * self.view_m
        follow.set_xlim(-half, half)
        follow.set_ylim(-half, half)
        follow.set_title("following the formation", fontsize="medium")
        follow.set_xlabel("x relative to the formation centre (m)")
        follow.set_ylabel("y relative to the formation centre (m)")
        centre = scenario.centerline
        self._animated(follow.plot(centre.x, centre.y, color="0.15", lw=1.0, ls=(0, (6, 2, 1, 2)),
                                   transform=moving)[0])
        for i, track in enumerate(scenario.tracks):
            self._animated(follow.plot(track.path.x, track.path.y, color=robot_color(i), lw=0.8, ls="--",
                                       alpha=0.5, transform=moving)[0])
        self.trails = [
            self._animated(follow.plot([], [], color=robot_color(i), lw=1.4, label=f"robot {i}",
                                       transform=moving)[0])
            for i in range(n)
        ]
        self.payload = self._animated(Polygon(
            np.zeros((len(self.outline), 2)), closed=True, zorder=3, alpha=0.55, facecolor=self.cmap(0.25),
            edgecolor="0.15", lw=1.0, label="payload", transform=moving,
        ))
        follow.add_patch(self.payload)

    def _build_robots(self, moving: Any, length_m: float | None, width_m: float | None) -> None:
        """Each robot's body disc, footprint, predicted horizon and reference point, and the clock."""
        from matplotlib.patches import Circle, Polygon

        from formation_mpc.outputs.plots import body_radii_of

        follow, n = self.follow, self.log.states.shape[1]
        self.radii = body_radii_of(self.scenario, self.log)
        self.sizes_m = [
            (1.6 * r if length_m is None else float(length_m), 1.2 * r if width_m is None else float(width_m))
            for r in self.radii
        ]
        self.bodies = []
        for i in range(n):  # the body to scale: a disc of the robot's radius
            body = self._animated(Circle((0.0, 0.0), self.radii[i], zorder=4, facecolor=robot_color(i),
                                         alpha=0.3, edgecolor="0.3", lw=0.8, transform=moving))
            follow.add_patch(body)
            self.bodies.append(body)
        self.footprints = []
        for i in range(n):
            patch = self._animated(Polygon(np.zeros((5, 2)), closed=True, zorder=5, facecolor=robot_color(i),
                                           edgecolor="0.05", lw=0.8, alpha=0.9, transform=moving))
            follow.add_patch(patch)
            self.footprints.append(patch)
        self.horizons = [
            self._animated(follow.plot([], [], color=robot_color(i), lw=1.0, marker=".", ms=4, zorder=6,
                                       label="predicted horizon" if i == 0 else None, transform=moving)[0])
            for i in range(n)
        ]
        self.references = [
            self._animated(follow.plot([], [], ls="none", marker="x", ms=7, mew=1.6, color=robot_color(i),
                                       zorder=7, label="reference point" if i == 0 else None,
                                       transform=moving)[0])
            for i in range(n)
        ]
        self.clock = self._animated(follow.text(
            0.02, 0.97, "", transform=follow.transAxes, va="top", ha="left", fontsize="medium",
            family="monospace", bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.7"}, zorder=8,
        ))

    def _finish_layout(self) -> None:
        """Aspect, grids, legend and colour bar; then lay out once, freeze it, cache the static picture."""
        from matplotlib.cm import ScalarMappable

        fig, follow = self.fig, self.follow
        for ax in (self.overview, follow):
            ax.set_aspect("equal", adjustable="box")
            ax.grid(True, lw=0.4, alpha=0.5)
        handles = [
            *self.trails, self.payload, self.horizons[0], self.references[0],
        ]
        follow.legend(handles=handles, loc="lower right", fontsize="x-small", framealpha=0.85, ncol=2)
        colorbar = fig.colorbar(ScalarMappable(self.norm, self.cmap), ax=follow, shrink=0.85, extend="max")
        colorbar.set_label("formation deviation (m)")
        fig.canvas.draw()
        fig.set_layout_engine("none")
        fig.canvas.draw()
        self.background = fig.canvas.copy_from_bbox(fig.bbox)

    def draw(self, k: int) -> None:
        """Update every moving artist to logged state ``k`` (does not render)."""
        log = self.log
        states = log.states[k]
        n = states.shape[0]
        for i in range(n):
            self.trails[i].set_data(log.states[: k + 1, i, 0], log.states[: k + 1, i, 1])
            self.overview_trails[i].set_data(log.states[: k + 1, i, 0], log.states[: k + 1, i, 1])
            self.footprints[i].set_xy(footprint(*states[i, :3], *self.sizes_m[i]))
            self.bodies[i].set_center((states[i, 0], states[i, 1]))
        gap = np.hypot(*(states[:, None, :2] - states[None, :, :2]).transpose(2, 0, 1))
        gap += np.diag(np.full(n, np.inf))
        touching = np.any(gap < self.radii[:, None] + self.radii[None, :], axis=1)
        for i in range(n):  # a body in contact is outlined red
            self.bodies[i].set_edgecolor("red" if touching[i] else "0.3")
            self.bodies[i].set_linewidth(2.0 if touching[i] else 0.8)
        polygon = states[self.outline, :2]
        colour = self.cmap(self.norm(self.deviation[k]))
        self.payload.set_xy(polygon)
        self.payload.set_facecolor(colour)
        self.overview_payload.set_xy(polygon)
        self.overview_payload.set_facecolor(colour)
        for i in range(n):
            if k < log.steps:
                self.horizons[i].set_data(log.predictions[k, i, :, 0], log.predictions[k, i, :, 1])
                self.references[i].set_data(log.references[k, i, :1], log.references[k, i, 1:2])
            else:  # the final state: no plan was made from it
                self.horizons[i].set_data([], [])
                self.references[i].set_data([], [])
        centre = states[:, :2].mean(axis=0)
        self.shift.clear().translate(-centre[0], -centre[1])
        half = 0.5 * self.view_m
        self.window.set_xy((centre[0] - half, centre[1] - half))
        mean_speed = float(np.mean(states[:, 3]))
        self.clock.set_text(
            f"t = {log.t[k]:6.2f} s\nmean speed {mean_speed:4.2f} m/s\ndeviation  {self.deviation[k]:.3f} m"
        )

    def render(self, k: int) -> np.ndarray:
        """Frame of logged state ``k`` as an RGB image (H, W, 3) of uint8."""
        self.draw(k)
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for artist in self.dynamic:
            artist.axes.draw_artist(artist)
        return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def ffmpeg_executable() -> str | None:
    """Path of an ``ffmpeg`` executable: matplotlib's setting, the ``PATH``, or ``imageio-ffmpeg``'s."""
    import shutil

    require_matplotlib()
    import matplotlib

    for candidate in (matplotlib.rcParams["animation.ffmpeg_path"], "ffmpeg"):
        found = shutil.which(candidate)
        if found:
            return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return None


def write_animation(
    scenario: Scenario,
    log: RunLog,
    path: str | FilePath,
    frame_dt_s: float = 0.1,
    progress: Callable[[int, int], None] | None = None,
    **animator_options: float,
) -> int:
    """Render a run to a GIF or MP4 file (by the suffix of ``path``); returns the frame count.

    Parameters
    ----------
    scenario, log : Scenario, RunLog
        The run.
    path : str or Path
        Output file, ``.gif`` (Pillow) or ``.mp4`` (needs ffmpeg). Written
        through a temporary file and a rename: never half-written.
    frame_dt_s : float
        Simulated time between frames (s), rounded to a whole number of
        control steps; playback is in real time.
    progress : callable, optional
        Called as ``progress(done, total)`` after each frame.
    **animator_options
        Passed to :class:`FormationAnimator` (``view_m``, ``dpi``, ...).
    """
    path = FilePath(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ANIMATION_FORMATS:
        raise InputError(f"animation: {path.name}: expected a .gif or .mp4 file name")
    ffmpeg = None
    if fmt == "mp4":
        ffmpeg = ffmpeg_executable()
        if ffmpeg is None:
            raise InputError(
                "animation: MP4 needs ffmpeg (install it, or pip install imageio-ffmpeg); GIF works without"
            )
    dt = float(scenario.settings.mpc.dt)
    indices = frame_indices(log.states.shape[0], dt, frame_dt_s)
    frame_s = frame_stride(dt, frame_dt_s) * dt
    animator = FormationAnimator(scenario, log, **animator_options)
    if ffmpeg is None:
        _write_gif(animator, indices, frame_s, path, progress)
    else:
        _write_mp4(animator, indices, frame_s, path, ffmpeg, progress)
    return int(indices.size)


def _write_gif(
    animator: FormationAnimator,
    indices: np.ndarray,
    frame_s: float,
    path: FilePath,
    progress: Callable[[int, int], None] | None,
) -> None:
    from PIL import Image

    frames: list = []
    for n, k in enumerate(indices):
        image = Image.fromarray(animator.render(int(k)))
        if not frames:
            frames.append(image.quantize(colors=255, method=Image.Quantize.MEDIANCUT))
        else:  # the first frame's palette for all: steady colours, cheap quantizing
            frames.append(image.quantize(palette=frames[0], dither=Image.Dither.NONE))
        if progress is not None:
            progress(n + 1, indices.size)
    buffer = io.BytesIO()
    frames[0].save(
        buffer, format="GIF", save_all=True, append_images=frames[1:], loop=0,
        duration=max(20, int(round(frame_s * 1000))), optimize=False,
    )
    write_bytes_atomic(path, buffer.getvalue())


def _write_mp4(
    animator: FormationAnimator,
    indices: np.ndarray,
    frame_s: float,
    path: FilePath,
    ffmpeg: str,
    progress: Callable[[int, int], None] | None,
) -> None:
    import subprocess

    width, height = animator.fig.canvas.get_width_height()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.mp4")
    command = [
        ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
        "-s", f"{width}x{height}", "-r", f"{1.0 / frame_s:.6g}", "-i", "-",
        # H.264 needs even sizes
        "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p", str(tmp),
    ]
    try:
        with subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
            assert proc.stdin is not None
            for n, k in enumerate(indices):
                proc.stdin.write(animator.render(int(k)).tobytes())
                if progress is not None:
                    progress(n + 1, indices.size)
            proc.stdin.close()
            error = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            if proc.wait() != 0:
                raise RuntimeError(f"ffmpeg failed: {error.strip()}")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
