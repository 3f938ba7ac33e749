"""Pictures for a measurement. Matplotlib is imported here only, lazily.

- `overlay`: the photo with the clicked and refined ends, the fitted curve
  and the chord, zoomed insets at both ends and at the point of largest sag
  (where the curve is drawn as two rails either side of it, so that the wire
  stays visible between them), and the sag (with its interval) written on it.
- `overlay_photo`: every conductor of one photo (`sagjax.measure_photo`) on
  one picture, each curve in its colour with its status, lowest points marked.
- `fitness_profile`: fitness against the searched sag/span ratio.
- `posterior`: the sag posterior with its 95 % interval (uncertainty="mcmc").
- `corner_plot`: the joint posterior of the sag and the inputs that move it
  most (uncertainty="mcmc"), drawn with the `corner` package.
- `budget_bars`: the linear budget's contributions as a bar chart.
- `save_and_show`: write a figure to a file, close it, and display the PNG
  inline when running inside Jupyter (what the notebooks use).
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np


def _mpl():
    # No matplotlib.use(): a notebook keeps its inline backend; a headless
    # process falls back to Agg by itself.
    import matplotlib.pyplot as plt

    return plt


def save_and_show(fig, path: str | Path, *, dpi: int = 80) -> Path:
    """Save `fig` to `path`, close it, and display the PNG when inside Jupyter
    (in plain Python the file is the output)."""
    plt = _mpl()
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    try:
        from IPython import get_ipython
        from IPython.display import Image, display
    except ImportError:
        return path
    if get_ipython() is not None:
        display(Image(filename=str(path)))
    return path


def _sag_point(curve: np.ndarray, ends: np.ndarray) -> int:
    """Index of the curve point farthest below the image chord (vertical px)."""
    (x1, y1), (x2, y2) = ends
    t = np.clip((curve[:, 0] - x1) / (x2 - x1 + 1e-12), 0, 1)
    chord_y = y1 + t * (y2 - y1)
    return int(np.argmax(curve[:, 1] - chord_y))


def _title(m) -> str:
    if m.status != "ok":
        # A refusal's message is a paragraph (where, what to check): wrap it
        # to the figure's width instead of letting it run off the picture.
        # (at most three lines: the full text is in the result's message).
        lines = textwrap.wrap(f"{m.status}: {m.message}", width=110)
        return "\n".join(lines[:3]) + (" ..." if len(lines) > 3 else "")
    s = f"sag {m.sag_m:.3f} m"
    if m.interval_95_m:
        s += f"   95 % interval {m.interval_95_m[0]:.3f}-{m.interval_95_m[1]:.3f} m"
    s += f"   [{m.method}, {m.model}]"
    extra = _engineering_title(m)
    return s + (f"\n{extra}" if extra else "")


def _engineering_title(m) -> str:
    """'clearance 7.81 m (7.53-8.09)   horizontal tension 2.70 kN (...)' or ''."""
    e = getattr(m, "engineering", None) or {}
    parts = []
    if e.get("clearance_m") is not None:
        t = f"clearance {e['clearance_m']:.2f} m"
        if e.get("clearance_interval_95_m"):
            t += " ({:.2f}-{:.2f} m)".format(*e["clearance_interval_95_m"])
        parts.append(t + f" at {e['clearance_at_m']:.1f} m from end 1")
    if e.get("horizontal_tension_n") is not None:
        t = f"horizontal tension {e['horizontal_tension_n'] / 1000:.3g} kN"
        if e.get("horizontal_tension_interval_95_n"):
            lo, hi = e["horizontal_tension_interval_95_n"]
            t += f" ({lo / 1000:.3g}-{hi / 1000:.3g} kN)"
        parts.append(t)
    return "   ".join(parts)


def _mark_lowest(ax, m, color="#ffd60a", label=True) -> None:
    """Mark the lowest conductor point (the clearance point) if it was measured."""
    e = getattr(m, "engineering", None) or {}
    p = e.get("clearance_point_px")
    if p is None or e.get("clearance_m") is None:
        return
    ax.plot(
        [p[0]],
        [p[1]],
        "v",
        color=color,
        mec="black",
        ms=9,
        label=f"lowest point (clearance {e['clearance_m']:.2f} m)" if label else None,
    )


INSET_RAIL_WIDTHS = 2.5  # the insets' rails: this many line-spread stds either side
INSET_RAIL_MIN_PX = 2.0


def inset_rails_px(curve_px: np.ndarray, measurement) -> list[np.ndarray]:
    """The fitted curve moved along its normals to either side, by
    INSET_RAIL_WIDTHS line-spread stds of the wire (at least
    INSET_RAIL_MIN_PX): a wire on the fit shows centred between the two."""
    from ._refine import offset_curve

    lsf_px = (measurement.diagnostics or {}).get("lsf_std_px")
    gap = INSET_RAIL_MIN_PX
    if lsf_px is not None and np.isfinite(lsf_px):
        gap = max(gap, INSET_RAIL_WIDTHS * float(lsf_px))
    return [offset_curve(curve_px, side * gap) for side in (-1.0, 1.0)]


def overlay(measurement, record, out_path: str | Path | None = None, *, image=None, dpi: int = 110):
    """Draw the fit on the photo; writes `out_path` (PNG) if given, returns the figure."""
    plt = _mpl()
    from ._imageio import read_color

    m = measurement
    if image is None:
        image = read_color(record.image_path, pixel_grid=record.pixel_grid)[..., ::-1]
    elif image.ndim == 2:
        image = np.repeat(np.clip(image, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    H, W = image.shape[:2]
    curve = np.asarray(m.curve_px)
    clicked = np.asarray(m.ends_px_clicked)
    used = np.asarray(m.ends_px)
    fig = plt.figure(figsize=(12, 8.5))
    title = _title(m)
    # Room above the photo for every line of the title (a refusal's has three).
    ax = fig.add_axes([0.03, 0.30, 0.94, 0.64 - 0.022 * title.count("\n")])
    ax.imshow(image, interpolation="lanczos" if max(H, W) < 3000 else "antialiased")
    if len(curve):
        ax.plot(curve[:, 0], curve[:, 1], "-", color="#ff3b30", lw=1.0, label="fitted curve")
        ax.plot(used[:, 0], used[:, 1], "--", color="#0a84ff", lw=0.8, label="chord")
    ax.plot(clicked[:, 0], clicked[:, 1], "x", color="yellow", ms=9, mew=2, label="clicked ends")
    if np.all(np.isfinite(used)):
        ax.plot(
            used[:, 0],
            used[:, 1],
            "o",
            mfc="none",
            mec="#30d158",
            ms=10,
            mew=1.5,
            label="ends used",
        )
    _mark_lowest(ax, m)
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_title(title, fontsize=11)
    ax.legend(loc="lower right", fontsize=8, framealpha=0.7)
    ax.set_xticks([])
    ax.set_yticks([])
    if len(curve):
        j = _sag_point(curve, used)
        spots = [("end 1", used[0]), ("largest sag", curve[j]), ("end 2", used[1])]
        half = max(12.0, 0.012 * max(H, W))
        rails = inset_rails_px(curve, m)
        for i, (label, c) in enumerate(spots):
            a = fig.add_axes([0.03 + i * 0.33, 0.02, 0.28, 0.26])
            a.imshow(image, interpolation="nearest")
            # Rails either side of the curve, not the curve itself: at this
            # zoom a line drawn on the wire hides the wire, and what the crew
            # checks here is that the wire runs centred between them.
            for rail in rails:
                a.plot(rail[:, 0], rail[:, 1], "-", color="#ff3b30", lw=0.8, alpha=0.9)
            a.plot(clicked[:, 0], clicked[:, 1], "x", color="yellow", ms=8, mew=1.5)
            a.plot(used[:, 0], used[:, 1], "o", mfc="none", mec="#30d158", ms=9, mew=1.2)
            a.set_xlim(c[0] - half * 1.5, c[0] + half * 1.5)
            a.set_ylim(c[1] + half, c[1] - half)
            a.set_title(
                f"{label} (x{W / (3 * half):.0f}; the curve: between the rails)", fontsize=8
            )
            a.set_xticks([])
            a.set_yticks([])
    if out_path is not None:
        fig.savefig(out_path, dpi=dpi)
        plt.close(fig)
    return fig


def overlay_photo(measurements, record, out_path=None, *, image=None, dpi: int = 110):
    """Every conductor of one photo (`sagjax.measure_photo`) on one picture:
    each fitted curve in its own colour, labelled with its name, status and
    sag (and clearance), the clicked ends, and the lowest points marked."""
    plt = _mpl()
    from ._imageio import read_color

    if image is None:
        image = read_color(record.image_path, pixel_grid=record.pixel_grid)[..., ::-1]
    elif image.ndim == 2:
        image = np.repeat(np.clip(image, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    H, W = image.shape[:2]
    fig = plt.figure(figsize=(12, 7.5))
    ax = fig.add_axes([0.03, 0.03, 0.94, 0.88])
    ax.imshow(image, interpolation="lanczos" if max(H, W) < 3000 else "antialiased")
    colors = ["#ff3b30", "#0a84ff", "#30d158", "#ff9f0a", "#bf5af2", "#64d2ff"]
    for i, m in enumerate(measurements):
        c = colors[i % len(colors)]
        name = m.conductor or f"conductor {i + 1}"
        what = f"sag {m.sag_m:.3f} m" if m.sag_m is not None else m.status
        e = m.engineering or {}
        if e.get("clearance_m") is not None:
            what += f", clearance {e['clearance_m']:.2f} m"
        curve = np.asarray(m.curve_px)
        if len(curve):
            ax.plot(curve[:, 0], curve[:, 1], "-", color=c, lw=1.0, label=f"{name}: {what}")
        clicked = np.asarray(m.ends_px_clicked)
        if np.all(np.isfinite(clicked)):
            ax.plot(clicked[:, 0], clicked[:, 1], "x", color=c, ms=8, mew=2)
        _mark_lowest(ax, m, color=c, label=False)
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    n_ok = sum(m.status == "ok" for m in measurements)
    ax.set_title(
        f"{len(measurements)} conductors, {n_ok} ok (x: clicked ends, v: lowest points)",
        fontsize=11,
    )
    ax.legend(loc="lower right", fontsize=8, framealpha=0.7)
    ax.set_xticks([])
    ax.set_yticks([])
    if out_path is not None:
        fig.savefig(out_path, dpi=dpi)
        plt.close(fig)
    return fig


def fitness_profile(measurement, out_path=None):
    """Fitness against the searched sag/span ratio, best candidate marked."""
    plt = _mpl()
    prof = measurement.diagnostics.get("profile")
    fig, ax = plt.subplots(figsize=(6, 3.2))
    if prof is not None:
        r, J = np.asarray(prof["sag_ratio"]), np.asarray(prof["fitness"])
        ax.plot(r, J, "-", lw=1)
        b = int(np.argmax(J))
        ax.axvline(r[b], color="C3", lw=0.8, ls="--", label=f"best grid ratio {r[b]:.4f}")
        if "sag_ratio" in measurement.diagnostics:
            ax.axvline(
                measurement.diagnostics["sag_ratio"],
                color="C2",
                lw=0.8,
                label=f"final {measurement.diagnostics['sag_ratio']:.4f}",
            )
        ax.legend(fontsize=8)
    ax.set_xlabel("sag / span")
    ax.set_ylabel("fitness")
    ax.set_title(f"fitness profile ({measurement.method})", fontsize=10)
    fig.tight_layout()
    if out_path is not None:
        fig.savefig(out_path, dpi=110)
        plt.close(fig)
    return fig


def posterior(measurement, out_path=None):
    """Histogram of sag samples with the 95 % interval (needs uncertainty="mcmc")."""
    plt = _mpl()
    u = measurement.uncertainty or {}
    samples = u.get("_sag_samples_m")
    fig, ax = plt.subplots(figsize=(6, 3.2))
    if samples is not None:
        ax.hist(samples, bins=60, density=True, color="C0", alpha=0.7)
        if measurement.interval_95_m:
            for v in measurement.interval_95_m:
                ax.axvline(v, color="C3", ls="--", lw=1)
    ax.set_xlabel("sag (m)")
    ax.set_title("sag posterior, 95 % interval", fontsize=10)
    fig.tight_layout()
    if out_path is not None:
        fig.savefig(out_path, dpi=110)
        plt.close(fig)
    return fig


def main_parameters(measurement, n: int = 4) -> list[str]:
    """The `n` sampled inputs with the largest budget contributions (the
    parameters worth a look in a corner plot), largest first."""
    u = measurement.uncertainty or {}
    names = list(u.get("_names") or [])
    ranked = sorted(measurement.budget or [], key=lambda r: -abs(r["contribution_m"]))
    return [r["input"] for r in ranked if r["input"] in names][:n]


def corner_plot(measurement, out_path=None, *, n_params: int = 4, max_points: int = 20000):
    """Corner plot of the posterior samples: the sag and the `n_params` inputs
    that contribute most to its uncertainty (needs uncertainty="mcmc")."""
    import corner

    plt = _mpl()
    u = measurement.uncertainty or {}
    if u.get("_samples") is None:
        raise ValueError("corner_plot needs a measurement made with uncertainty='mcmc'")
    names = list(u["_names"])
    chosen = main_parameters(measurement, n_params)
    cols = [np.asarray(u["_sag_samples_m"], float)]
    cols += [np.asarray(u["_samples"], float)[:, names.index(c)] for c in chosen]
    data = np.stack(cols, axis=1)
    step = max(1, len(data) // max_points)  # thin for drawing only
    fig = corner.corner(
        data[::step],
        labels=["sag (m)", *chosen],
        quantiles=[0.025, 0.5, 0.975],
        show_titles=False,
        label_kwargs={"fontsize": 8},
    )
    if out_path is not None:
        fig.savefig(out_path, dpi=90)
        plt.close(fig)
    return fig


def budget_bars(measurement, out_path=None):
    """Contribution of each input to the combined standard uncertainty."""
    plt = _mpl()
    rows = measurement.budget or []
    fig, ax = plt.subplots(figsize=(6, 0.35 * max(len(rows), 3) + 1))
    if rows:
        names = [r["input"] for r in rows]
        vals = [abs(r["contribution_m"]) * 1000 for r in rows]
        ax.barh(names, vals, color="C0")
        ax.invert_yaxis()
    ax.set_xlabel("contribution to u(sag) (mm)")
    ax.set_title("uncertainty budget", fontsize=10)
    fig.tight_layout()
    if out_path is not None:
        fig.savefig(out_path, dpi=110)
        plt.close(fig)
    return fig
