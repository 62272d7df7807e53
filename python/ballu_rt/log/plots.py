"""Pictures of a run from its log: the simulator's figures (``ballu_rt.sim.plots``) and one plot per channel.

A log with ``sim_observation`` (the Table 4.1 variables) gets exactly the figures ``ballu-rt sim walk`` draws
(Fig. 4.6, 4.7, and the top view in 3D); with ``sim_qpos`` and ``sim_info`` also a video of the run, rendered
by replaying the joint positions in the model ``sim_info`` names (``ballu_rt.sim.video``). Every other logged
channel gets a time plot of its numeric fields, on the record's own time (``sim_time_ns`` or ``t_ns``) when it
has one, else the bus publish time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ballu_rt.log.reader import ChannelLog, Log

MAX_PANELS = 8


def observation_columns(channel: ChannelLog) -> dict[str, np.ndarray]:
    """``sim_observation`` records as the simulator's column dict (``time_s`` + one array per field)."""
    rec = channel.records
    cols = {"time_s": rec["sim_time_ns"].astype(np.float64) * 1e-9}
    for name in rec.dtype.names:
        if name != "sim_time_ns":
            cols[name] = rec[name].astype(np.float64)
    return cols


def _time_axis(channel: ChannelLog) -> tuple[np.ndarray, str]:
    names = channel.records.dtype.names
    for field, label in (("sim_time_ns", "simulated time [s]"), ("t_ns", "t_ns [s]")):
        if field in names:
            t = channel.records[field].astype(np.float64) * 1e-9
            return t - (t[0] if field == "t_ns" and t[0] > 1e6 else 0.0), label
    t = channel.t_ns.astype(np.float64) * 1e-9
    return t - t[0], "bus publish time [s]"


def plot_channel(channel: ChannelLog, out_dir: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = channel.records
    fields = [n for n in rec.dtype.names if n not in ("t_ns", "sim_time_ns")
              and rec.dtype.fields[n][0].base.kind in "biuf" and rec.dtype.fields[n][0].base.itemsize <= 8
              and int(np.prod(rec.dtype.fields[n][0].shape or (1,))) <= 8]
    if not fields or not len(channel):
        return None
    fields = fields[:MAX_PANELS]
    t, label = _time_axis(channel)
    fig, axes = plt.subplots(len(fields), 1, figsize=(9, 1.6 + 1.5 * len(fields)), sharex=True,
                             constrained_layout=True, squeeze=False)
    for ax, name in zip(axes[:, 0], fields, strict=True):
        values = rec[name].astype(np.float64).reshape(len(rec), -1)
        for k in range(values.shape[1]):
            ax.plot(t, values[:, k], lw=0.8, label=f"[{k}]" if values.shape[1] > 1 else None)
        if values.shape[1] > 1:
            ax.legend(loc="upper right", fontsize=7, ncol=values.shape[1])
        ax.set_ylabel(name, fontsize=8)
    axes[-1, 0].set_xlabel(label)
    fig.suptitle(f"channel {channel.name}: {len(channel)} records")
    path = out_dir / f"channel_{channel.name}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _text(field: np.ndarray) -> str:
    return bytes(field.astype(np.uint8)).split(b"\0", 1)[0].decode()


def render_video(log: Log, out_dir: Path) -> Path:
    """The run's video from ``sim_qpos``, in the model described by ``sim_info``."""
    from ballu_rt.errors import BalluError
    from ballu_rt.robot import parse_override
    from ballu_rt.sim.simulator import BalluSim
    from ballu_rt.sim.video import write_video

    info = log["sim_info"].records[-1]
    robot, mode = _text(info["robot"]), _text(info["mode"])
    overrides = dict(parse_override(o) for o in _text(info["overrides"]).split(";") if o)
    model = BalluSim(robot, mode, overrides=overrides).model
    if model.nq != int(info["nq"]):
        raise BalluError(f"the log's model has nq = {int(info['nq'])}, {robot} {mode} now has {model.nq}: "
                         "the robot file changed since the run")
    rec = log["sim_qpos"].records
    return write_video(model, rec["qpos"][:, :model.nq], rec["sim_time_ns"] * 1e-9, out_dir / "walk",
                       progress=True)


def plot_log(log: Log, out_dir: str | Path, *, video: bool = False) -> list[Path]:
    """Write the figures (and, with ``video``, the video) of ``log`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    if video:
        if "sim_qpos" not in log.channels or "sim_info" not in log.channels:
            from ballu_rt.errors import BalluError

            raise BalluError("a video needs the channels sim_qpos and sim_info in the log (log them too)")
        paths.append(render_video(log, out))
    if "sim_observation" in log.channels and len(log.channels["sim_observation"]):
        from ballu_rt.sim.plots import plot_walk

        namespace = log.metadata.get("namespace", "")
        paths += plot_walk(observation_columns(log.channels["sim_observation"]), out,
                           title=f"(from the log of '{namespace}')" if namespace else "(from a log)")
    for name in sorted(log.channels):
        if name in ("sim_observation", "sim_qpos", "sim_info"):
            continue
        path = plot_channel(log.channels[name], out)
        if path is not None:
            paths.append(path)
    return paths
