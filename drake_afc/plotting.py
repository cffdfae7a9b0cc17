"""Figures of a run and of a sweep (matplotlib, no display needed).

A run draws the paper's Figure 3 panels, one PNG each plus a combined sheet:
(a) task-space trajectory vs reference, (b) tracking errors, (c) joint trajectories and torques,
(d) contact force vs F_d, (e) stiffness estimate vs K_e (when the force loop runs).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pydrake.math import RollPitchYaw, RotationMatrix  # noqa: E402

from drake_afc.math.pose_error import orientation_error  # noqa: E402
from drake_afc.math.task_state import rotation_from_quaternion_wxyz  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _rpy(quaternions: np.ndarray) -> np.ndarray:
    """Unwrapped roll-pitch-yaw angles (rad) of a series of (w, x, y, z) quaternions."""
    angles = np.array([RollPitchYaw(RotationMatrix(rotation_from_quaternion_wxyz(q))).vector() for q in quaternions])
    return np.unwrap(angles, axis=0)


def draw_task_trajectory(axes, ts: dict) -> None:
    """(a) position and roll-pitch-yaw of the tool point against the reference; axes: 6 Axes."""
    t = ts["task_pose/t"]
    actual = np.hstack([ts["task_pose"][:, :3], _rpy(ts["task_pose"][:, 3:7])])
    desired = np.hstack([ts["desired_task_state"][:, :3], _rpy(ts["desired_task_state"][:, 3:7])])
    labels = ["x (m)", "y (m)", "z (m)", "roll (rad)", "pitch (rad)", "yaw (rad)"]
    for i, (ax, label) in enumerate(zip(axes, labels)):
        ax.plot(t, actual[:, i], label="actual")
        ax.plot(t, desired[:, i], "--", label="reference")
        ax.set_ylabel(label)
    axes[0].legend(loc="best", fontsize="small")


def draw_tracking_errors(ax_position, ax_orientation, ts: dict) -> None:
    """(b) components of e_p (mm) and of the quaternion error e_o, with their norms."""
    t = ts["task_pose/t"]
    e_p = (ts["task_pose"][:, :3] - ts["desired_task_state"][:, :3]) * 1e3
    e_o = np.array([orientation_error(rotation_from_quaternion_wxyz(a[3:7]), rotation_from_quaternion_wxyz(b[3:7]))[0]
                    for a, b in zip(ts["task_pose"], ts["desired_task_state"])])
    for i, axis in enumerate("xyz"):
        ax_position.plot(t, e_p[:, i], label=f"e_p{axis}")
        ax_orientation.plot(t, e_o[:, i], label=f"e_o{axis}")
    ax_position.plot(t, np.linalg.norm(e_p, axis=1), "k", linewidth=0.8, label="|e_p|")
    ax_orientation.plot(t, np.linalg.norm(e_o, axis=1), "k", linewidth=0.8, label="|e_o|")
    ax_position.set_ylabel("position error (mm)")
    ax_orientation.set_ylabel("orientation error (quaternion vector)")
    for ax in (ax_position, ax_orientation):
        ax.legend(loc="best", fontsize="x-small", ncol=2)


def draw_joints(ax_positions, ax_torques, ts: dict) -> None:
    """(c) joint trajectories (deg) and applied joint torques (N m)."""
    for i in range(7):
        ax_positions.plot(ts["state/t"], np.rad2deg(ts["state"][:, i]), label=f"q{i + 1}")
        ax_torques.plot(ts["applied_torque/t"], ts["applied_torque"][:, i], label=f"tau{i + 1}")
    ax_positions.set_ylabel("joint position (deg)")
    ax_torques.set_ylabel("joint torque (N m)")
    for ax in (ax_positions, ax_torques):
        ax.legend(loc="best", fontsize="x-small", ncol=4)


def draw_contact_force(ax, ts: dict, normal: np.ndarray, desired_force: float) -> None:
    """(d) measured normal contact force against F_d."""
    force = -ts["contact_wrench"][:, :3] @ normal
    ax.plot(ts["contact_wrench/t"], force, label="f (measured)")
    ax.axhline(desired_force, color="k", linestyle="--", label="F_d")
    ax.set_ylabel("contact force (N)")
    ax.legend(loc="best", fontsize="small")


def draw_stiffness_estimate(ax, ts: dict, true_stiffness: float) -> None:
    """(e) the stiffness estimate against the true K_e."""
    ax.plot(ts["stiffness_estimate/t"], ts["stiffness_estimate"][:, 0], label="K_e estimate")
    ax.axhline(true_stiffness, color="k", linestyle="--", label="K_e (true)")
    ax.set_ylabel("stiffness (N/m)")
    ax.legend(loc="best", fontsize="small")


def write_run_figures(result, fig_dir: Path) -> dict:
    """Figure 3 (a)-(e) of one run, one PNG each plus fig3_combined.png; returns {name: path}."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    ts = result.timeseries
    normal = result.handles.surface_normal
    desired_force = result.scenario.force_loop.desired_force
    has_estimate = "stiffness_estimate" in ts
    files = {}

    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    draw_task_trajectory(axes.flat, ts)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle("(a) task-space trajectory of the tool point vs reference (world frame)")
    files["fig3_a"] = _save(fig, fig_dir / "fig3_a_task_trajectory.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    draw_tracking_errors(axes[0], axes[1], ts)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("(b) tracking errors")
    files["fig3_b"] = _save(fig, fig_dir / "fig3_b_tracking_errors.png")

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    draw_joints(axes[0], axes[1], ts)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("(c) joint trajectories and torques")
    files["fig3_c"] = _save(fig, fig_dir / "fig3_c_joints.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    draw_contact_force(ax, ts, normal, desired_force)
    ax.set_xlabel("t (s)")
    ax.set_title("(d) contact force")
    files["fig3_d"] = _save(fig, fig_dir / "fig3_d_contact_force.png")

    if has_estimate:
        fig, ax = plt.subplots(figsize=(8, 4))
        draw_stiffness_estimate(ax, ts, result.scenario.surface.stiffness)
        ax.set_xlabel("t (s)")
        ax.set_title("(e) environment stiffness estimate")
        files["fig3_e"] = _save(fig, fig_dir / "fig3_e_stiffness_estimate.png")

    fig = plt.figure(figsize=(15, 13))
    grid = fig.add_gridspec(5, 6)
    draw_task_trajectory([fig.add_subplot(grid[i // 3, 2 * (i % 3):2 * (i % 3) + 2]) for i in range(6)], ts)
    draw_tracking_errors(fig.add_subplot(grid[2, 0:3]), fig.add_subplot(grid[2, 3:6]), ts)
    draw_joints(fig.add_subplot(grid[3, 0:3]), fig.add_subplot(grid[3, 3:6]), ts)
    draw_contact_force(fig.add_subplot(grid[4, 0:3]), ts, normal, desired_force)
    if has_estimate:
        draw_stiffness_estimate(fig.add_subplot(grid[4, 3:6]), ts, result.scenario.surface.stiffness)
    for ax in fig.axes:
        ax.set_xlabel("t (s)", fontsize="small")
    fig.suptitle(f"{result.scenario.name}: (a) trajectory, (b) errors, (c) joints, (d) force"
                 + (", (e) stiffness estimate" if has_estimate else ""))
    files["fig3_combined"] = _save(fig, fig_dir / "fig3_combined.png")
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
