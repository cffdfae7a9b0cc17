"""Figures of a run (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_afc.metrics import tracking_errors  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_task_tracking(ts: dict, path: Path) -> Path:
    t = ts["task_pose/t"]
    p, p_d = ts["task_pose"][:, :3], ts["desired_task_state"][:, :3]
    position_error, orientation_error = tracking_errors(ts["task_pose"], ts["desired_task_state"])
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for i, (ax, label) in enumerate(zip(axes.flat[:3], "xyz")):
        ax.plot(t, p[:, i], label=f"{label}")
        ax.plot(t, p_d[:, i], "--", label=f"{label}_d")
        ax.set_ylabel(f"{label} (m)")
        ax.legend(loc="best")
    ax = axes.flat[3]
    ax.semilogy(t, np.maximum(position_error, 1e-7), label="|e_p| (m)")
    ax.semilogy(t, np.maximum(orientation_error, 1e-7), label="|e_o| (rad)")
    ax.set_ylabel("tracking error")
    ax.legend(loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle("Task-space tracking of the tool point (world frame)")
    return _save(fig, path)


def plot_contact_force(ts: dict, normal: np.ndarray, desired_force: float, path: Path) -> Path:
    t = ts["contact_wrench/t"]
    force = -ts["contact_wrench"][:, :3] @ normal
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, force, label="f (measured)")
    ax.axhline(desired_force, color="k", linestyle="--", label="F_d")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("normal contact force (N)")
    ax.legend(loc="best")
    return _save(fig, path)


def plot_joint_torques(ts: dict, effort_limits: np.ndarray, path: Path) -> Path:
    t = ts["applied_torque/t"]
    fig, ax = plt.subplots(figsize=(8, 4))
    for i in range(7):
        ax.plot(t, ts["applied_torque"][:, i] / effort_limits[i], label=f"joint {i + 1}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("applied torque / effort limit")
    ax.legend(loc="best", ncol=4, fontsize="small")
    return _save(fig, path)


def plot_stiffness_estimate(ts: dict, true_stiffness: float, path: Path) -> Path:
    t = ts["stiffness_estimate/t"]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, ts["stiffness_estimate"][:, 0], label="K_e estimate")
    ax.axhline(true_stiffness, color="k", linestyle="--", label="K_e (true)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("stiffness (N/m)")
    ax.legend(loc="best")
    return _save(fig, path)


def write_run_figures(result, fig_dir: Path) -> dict:
    """The standard figures of one run; returns {name: path}."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    ts = result.timeseries
    handles = result.handles
    files = {
        "task_tracking": plot_task_tracking(ts, fig_dir / "task_tracking.png"),
        "contact_force": plot_contact_force(ts, handles.surface_normal, result.scenario.force_loop.desired_force,
                                            fig_dir / "contact_force.png"),
        "joint_torques": plot_joint_torques(ts, handles.sim.plant.GetEffortUpperLimits()[:7],
                                            fig_dir / "joint_torques.png"),
    }
    if "stiffness_estimate" in ts:
        files["stiffness_estimate"] = plot_stiffness_estimate(ts, result.scenario.surface.stiffness,
                                                              fig_dir / "stiffness_estimate.png")
    return files
