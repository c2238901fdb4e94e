"""Animation of the tethered net of a stored net-plant run (GIF, or MP4 through ffmpeg)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from tsnr_cli.report.figures import _net_frames, _sample_index, draw_net, net_view
from tsnr_cli.report.runs import ReportError, run_name, stopped_after
from tsnr_cli.report.style import RC, agent_colour
from tsnr_cli.io.results import load_result


def frame_indices(n_stored: int, max_frames: int) -> np.ndarray:
    """Stored samples an animation shows: at most ``max_frames`` (at least 1), all of them
    when they fit, else every ``ceil((n - 1) / (max_frames - 1))``-th from the first, the
    last stored sample included (one frame: the last, where the run ended)."""
    if n_stored <= 0:
        return np.zeros(0, dtype=int)
    max_frames = max(1, max_frames)
    if n_stored <= max_frames:
        return np.arange(n_stored)
    if max_frames == 1:
        return np.array([n_stored - 1])
    # with this stride the strided samples and the last are at most max_frames (the first
    # max_frames - 1 strides reach the last sample or beyond it)
    stride = math.ceil((n_stored - 1) / (max_frames - 1))
    idx = np.arange(0, n_stored, stride)
    return idx if idx[-1] == n_stored - 1 else np.append(idx, n_stored - 1)


def animate(path: Path, out: Path, fps: int = 20, max_frames: int = 300, progress=None) -> Path:
    """Animate the net of a stored run: mesh, nodes, towing cables and spacecraft; each
    frame of a run that did not complete says so under its title, as the report does
    (``(incomplete: killed while running after 276 steps)``).

    Parameters
    ----------
    path : Path
        Result file of a ``net``-plant run (``net/node_position``, ``net/elements``).
    out : Path
        Output file: ``.gif`` (matplotlib's PillowWriter) or ``.mp4`` (needs ffmpeg on
        the PATH).
    fps : int
        Frames per second.
    max_frames : int
        At most this many frames (at least 1): the stored net samples, strided to fit,
        the first and the last kept (:func:`frame_indices`).
    progress : callable, optional
        ``progress(done, total)`` after each frame (a frame takes 0.1-0.2 s to draw).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ResultFileError
        The file is missing, not a tsnr result, or has no net data.
    ReportError
        Unsupported suffix, ``fps < 1``, or ``.mp4`` without ffmpeg.
    """
    import matplotlib as mpl
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from matplotlib.figure import Figure

    res = load_result(path)
    times, pos = _net_frames(res)
    out = Path(out)
    if fps < 1:
        raise ReportError(f"fps = {fps}: give at least 1 frame per second (e.g. 20)")
    if max_frames < 1:
        raise ReportError(f"max_frames = {max_frames}: give at least 1 frame (e.g. 300)")
    suffix = out.suffix.lower()
    if suffix == ".gif":
        writer = PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not FFMpegWriter.isAvailable():
            raise ReportError(f"{out}: writing MP4 needs ffmpeg on the PATH; install it or write a .gif instead")
        writer = FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    else:
        raise ReportError(f"{out}: unsupported animation format {out.suffix!r}; use .gif or .mp4")
    out.parent.mkdir(parents=True, exist_ok=True)

    state = np.asarray(res["state"], dtype=float)[..., :3]
    picks = frame_indices(times.size, max_frames)
    sample = np.array([_sample_index(res, times[s]) for s in picks])
    # a camera that follows the formation with one fixed span, so sizes compare across frames
    half = 1.0
    for s, k in zip(picks, sample):
        pts = np.vstack([pos[s], state[k]])
        half = max(half, float((pts.max(axis=0) - pts.min(axis=0)).max()) / 2)
    half *= 1.08
    name = run_name(res)
    # a run that did not complete is marked on every frame, as the report marks it; on a
    # line of its own, since a failed run's status is a whole message (shortened here)
    note = "" if res.complete else "\n" + textwrap.shorten(f"(incomplete: {stopped_after(res)})", 110, placeholder=" …)")

    rc = {**RC, "savefig.bbox": None}  # every frame must have the same size
    with mpl.rc_context(rc):
        fig = Figure(figsize=(7.2, 6.4), dpi=100)
        ax = fig.add_subplot(projection="3d")
        fig.subplots_adjust(left=0.02, right=0.95, bottom=0.03, top=0.93)
        with writer.saving(fig, str(out), dpi=100):
            for n, (s, k) in enumerate(zip(picks, sample), 1):
                ax.cla()
                draw_net(ax, res, pos[s], state[k], legend=True)
                mid = (np.vstack([pos[s], state[k]]).max(axis=0) + np.vstack([pos[s], state[k]]).min(axis=0)) / 2
                for i in range(state.shape[1]):
                    # the path so far, cut where it leaves the moving box (3D lines are not clipped)
                    trail = state[: k + 1, i].copy()
                    trail[np.any(np.abs(trail - mid) > half, axis=1)] = np.nan
                    ax.plot(*trail.T, color=agent_colour(i), lw=0.8, alpha=0.55)
                # the thin lines in the legend too (each is drawn in its spacecraft's colour)
                ax.plot([], [], [], color="0.45", lw=0.8, alpha=0.55, label="paths so far")
                net_view(ax, mid, half, labelpad=2)
                ax.set_title(f"{name}: net and spacecraft, t = {times[s]:.1f} s{note}", fontsize=10)
                ax.legend(loc="upper left", fontsize=7.5, ncols=2, frameon=False)
                writer.grab_frame()
                if progress is not None:
                    progress(n, len(picks))
    return out
