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


def _case_series(out_dir: Path, rows: list[dict]):
    """(row, timeseries) of the cases that finished, in order."""
    for row in rows:
        path = out_dir / "cases" / row["case"] / "timeseries.npz"
        if row["status"] == "ok" and path.is_file():
            with np.load(path) as data:
                yield row, {key: data[key] for key in data.files}


def write_sweep_figures(sweep, rows: list[dict], out_dir: Path) -> dict:
    """Comparison figures of a sweep: per-case overlays of the force, the stiffness estimate, joint and
    null-space velocities (Figure 4 (a)-(d) of the paper for the eta sweep), and a table figure of metrics."""
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    series = list(_case_series(out_dir, rows))
    files = {}
    if not series:
        return files
    prefix = "fig4" if sweep.figures == "paper_fig4" else "sweep"
    normal = np.asarray([0.0, 0.0, -1.0])

    fig, ax = plt.subplots(figsize=(8, 4))
    have_estimate = False
    for row, ts in series:
        if "stiffness_estimate" in ts:
            have_estimate = True
            ax.plot(ts["stiffness_estimate/t"], ts["stiffness_estimate"][:, 0], label=row["case"])
    if have_estimate:
        true_values = {row.get("true_stiffness_n_per_m") for row, _ in series}
        for value in true_values:
            if value is not None:
                ax.axhline(float(value), color="k", linestyle="--", linewidth=0.8)
        # A diverging case (above Theorem 2's bound) would flatten the others: clip the axis and say so.
        typical = max(float(v) for v in true_values if v is not None) if true_values - {None} else 1.0
        ax.set_ylim(0.0, 3.0 * typical)
        contacts = [float(row["first_contact_time_s"]) for row, _ in series if row.get("first_contact_time_s")]
        if contacts:
            ax.set_xlim(min(contacts) - 0.2, max(ts["stiffness_estimate/t"][-1] for _, ts in series))
        ax.set_xlabel("t (s)")
        ax.set_ylabel("K_e estimate (N/m), axis clipped at 3 K_e")
        ax.legend(loc="best", fontsize="small")
        files["stiffness"] = _save(fig, fig_dir / f"{prefix}_a_stiffness_estimate.png")
    else:
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    for row, ts in series:
        force = -ts["contact_wrench"][:, :3] @ normal
        ax.plot(ts["contact_wrench/t"], force, label=row["case"])
    for value in {row.get("desired_force_n") for row, _ in series}:
        if value is not None:
            ax.axhline(float(value), color="k", linestyle="--", linewidth=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("normal contact force (N)")
    ax.legend(loc="best", fontsize="small")
    files["force"] = _save(fig, fig_dir / f"{prefix}_b_contact_force.png")

    fig, axes = plt.subplots(len(series), 1, figsize=(8, 1.8 * len(series) + 1), sharex=True, squeeze=False)
    for ax, (row, ts) in zip(axes[:, 0], series):
        ax.plot(ts["state/t"], ts["state"][:, 7:14])
        ax.set_ylabel("qdot (rad/s)", fontsize="small")
        ax.set_title(row["case"], fontsize="small")
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].legend([f"joint {i + 1}" for i in range(7)], ncol=7, fontsize="x-small", loc="upper right")
    files["joint_velocities"] = _save(fig, fig_dir / f"{prefix}_c_joint_velocities.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    for row, ts in series:
        ax.plot(ts["null_velocity/t"], ts["null_velocity"][:, 0], label=row["case"])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("null-space velocity v")
    ax.legend(loc="best", fontsize="small")
    files["null_velocity"] = _save(fig, fig_dir / f"{prefix}_d_null_velocity.png")
    return files
