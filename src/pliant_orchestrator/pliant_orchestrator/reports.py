"""Figures of a run, made from the data files the nodes (or the experiment mode) left in
its run directory: the same figures for an orchestrated run and for an experiment."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pliant_core.needle.task import NeedleTrace
from pliant_core.shape.trace import ShapeTrace
from pliant_core.target_point.task import TargetTrace


def _plan_view(ax: Any) -> None:
    """Equal-aspect x–y axes in mm with grid and legend (the shape and target figures)."""
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)


def _save(fig: Any, path: Path, out: list[Path]) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    out.append(path)


def _closed(p: np.ndarray) -> np.ndarray:
    return np.vstack([p, p[:1]]) if len(p) else p


def shape_report(run_dir: Path) -> list[Path]:
    traces = sorted(run_dir.glob("shape_trace*.npz"))
    if not traces:
        return []
    loaded = [ShapeTrace.load(p) for p in traces]
    out: list[Path] = []
    fig, axes = plt.subplots(1, len(loaded), figsize=(5.2 * len(loaded), 5), squeeze=False)
    for ax, tr in zip(axes[0], loaded, strict=True):
        mm = 1e3
        ax.plot(*(_closed(tr.boundary_initial) * mm).T, "--", color="0.55", label="initial")
        ax.plot(*(_closed(tr.desired_curve) * mm).T, "-", color="tab:green", lw=2, label="desired")
        if tr.boundary_final is not None and len(tr.boundary_final):
            ax.plot(*(_closed(tr.boundary_final) * mm).T, "-", color="tab:blue", label="final")
        if tr.contacts_final is not None and len(tr.contacts_final):
            ax.plot(*(tr.contacts_final * mm).T, "o", ms=3, color="tab:red", label="contacts (final)")
        final = tr.rms[-1] * 1e3 if tr.rms else float("nan")
        ax.set_title(f"{tr.label}: final RMS error {final:.3f} mm")
        _plan_view(ax)
    _save(fig, run_dir / "shapes.png", out)

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for tr in loaded:
        t = np.asarray(tr.t)
        if len(t):
            ax.semilogy(t - t[0], np.maximum(np.asarray(tr.rms), 1e-9) * 1e3, label=tr.label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("RMS shape error [mm]")
    ax.set_title("RMS shape error vs time")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    _save(fig, run_dir / "rms_error.png", out)
    return out


def target_report(run_dir: Path) -> list[Path]:
    """target_path.png (object, contacts, pushes, reference and path), finger_forces.png and
    observer_energies.png (per finger, vs time from the start of the motion)."""
    path = run_dir / "target_trace.npz"
    if not path.exists():
        return []
    tr = TargetTrace.load(path)
    mm = 1e3
    out: list[Path] = []
    fig, ax = plt.subplots(figsize=(5.6, 5.4))
    ax.plot(*(_closed(tr.boundary_initial) * mm).T, "-", color="0.6", label="object (initial)")
    for k, (p, u) in enumerate(zip(tr.contacts, tr.directions, strict=True)):
        ax.annotate("", xy=p * mm + u * 8, xytext=p * mm - u * 4,
                    arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 2})
        lx, ly = p * mm - u * 9
        ax.text(float(lx), float(ly), f"finger {k}", ha="center", va="center", fontsize=8, color="tab:red")
    target = np.asarray(tr.target).reshape(-1, 2)
    desired = np.asarray(tr.desired).reshape(-1, 2)
    if len(desired):
        ax.plot(*(desired * mm).T, "--", color="tab:green", label="reference")
    if len(target):
        ax.plot(*(target * mm).T, "-", color="tab:blue", label="target path")
        err = float(np.linalg.norm(target[-1] - tr.goal)) * mm
    else:
        err = float("nan")
    ax.plot(*(tr.start * mm), "ko", ms=4, label="start")
    ax.plot(*(tr.goal * mm), "*", color="tab:green", ms=12, label="goal")
    ax.set_title(f"{tr.label}: final target error {err:.3f} mm")
    _plan_view(ax)
    _save(fig, run_dir / "target_path.png", out)
    t0 = float(tr.t[0]) if tr.t else 0.0
    for column, name, ylabel, title in ((3, "finger_forces.png", "push force [N]", "Finger forces (push only)"),
                                        (1, "observer_energies.png", "observer energy [mJ]",
                                         "Passivity observers (≥ 0: passive)")):
        fig, ax = plt.subplots(figsize=(6.5, 4))
        scale = 1e3 if column == 1 else 1.0
        for k in sorted(tr.ports):
            rows = np.asarray(tr.ports[k], dtype=float).reshape(-1, 4)
            ax.plot(rows[:, 0] - t0, rows[:, column] * scale, label=f"finger {k}")
        if column == 1:
            ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend()
        _save(fig, run_dir / name, out)
    return out


def _draw(ax: Any, axes: tuple[int, int] | None, p: np.ndarray, *args: Any, **kw: Any) -> None:
    """Plot points p (n, 3) in 3-D (axes None) or their projection on two axes."""
    if len(p):
        if axes is None:
            ax.plot(p[:, 0], p[:, 1], p[:, 2], *args, **kw)
        else:
            ax.plot(p[:, axes[0]], p[:, axes[1]], *args, **kw)


def needle_report(run_dir: Path) -> list[Path]:
    """needle_path.png (3-D: true, measured, estimated path, target; without feedback when
    the experiment computed it) and needle_error.png (tip-to-target distance and EKF error vs
    insertion depth)."""
    path = run_dir / "needle_trace.npz"
    if not path.exists():
        return []
    tr = NeedleTrace.load(path)
    mm = 1e3
    true = np.asarray(tr.true).reshape(-1, 3) * mm
    est = np.asarray(tr.estimate).reshape(-1, 3) * mm
    meas = np.asarray(tr.measured).reshape(-1, 3) * mm
    target = np.asarray(tr.target) * mm
    out: list[Path] = []
    meas = meas[np.all(np.isfinite(meas), axis=1)]
    open_loop = np.asarray(tr.open_loop).reshape(-1, 3) * mm if tr.open_loop is not None else np.zeros((0, 3))
    err = float(np.linalg.norm(true[-1] - target)) if len(true) else float("nan")
    fig = plt.figure(figsize=(14, 4.8))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    views = [(ax3, None), (fig.add_subplot(1, 3, 2), (0, 2)), (fig.add_subplot(1, 3, 3), (1, 2))]
    for ax, axes in views:
        _draw(ax, axes, meas, ".", ms=1.5, color="0.65", label="measured (tracker)")
        _draw(ax, axes, open_loop, "-", color="tab:red", lw=1.5, label="without feedback")
        _draw(ax, axes, true, "-", color="tab:blue", lw=2, label="true tip (with feedback)")
        _draw(ax, axes, est, "--", color="tab:orange", lw=1.2, label="EKF estimate")
        _draw(ax, axes, target[None, :], "*", color="tab:green", ms=14, label="target")
        names = ("x [mm]", "y [mm]", "depth z [mm]")
        if axes is None:
            ax.set_xlabel(names[0])
            ax.set_ylabel(names[1])
            ax.set_zlabel(names[2])
            ax.set_box_aspect((1.0, 1.0, 2.0))
        else:
            ax.set_xlabel(names[axes[0]])
            ax.set_ylabel(names[axes[1]])
            ax.grid(alpha=0.3)
    views[0][0].set_title(f"{tr.label}: tip error {err:.2f} mm")
    views[1][0].set_title("side view (x–z)")
    views[2][0].set_title("side view (y–z)")
    views[2][0].legend(fontsize=8, loc="lower right")
    _save(fig, run_dir / "needle_path.png", out)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    depth = np.asarray(tr.depth) * mm
    if len(true) and len(depth) == len(true):
        ax.plot(depth, np.linalg.norm(true - target, axis=1), label="tip to target")
        ax.plot(depth, np.linalg.norm(est - true, axis=1), label="EKF position error")
    ax.set_xlabel("insertion depth [mm]")
    ax.set_ylabel("distance [mm]")
    ax.set_yscale("log")
    ax.set_title("Error vs insertion depth")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    _save(fig, run_dir / "needle_error.png", out)
    return out


def make_report(kind: str, run_dir: Path) -> list[Path]:
    """The figures of task ``kind`` from the traces in ``run_dir`` (ValueError for an unknown kind)."""
    from pliant_orchestrator.tasks import by_name

    return by_name(kind).report(run_dir)
