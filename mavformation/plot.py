"""The paper's Figs. 6-7 panels from a run's history, as one PNG.

A run's history can be saved beside its report (``R.history.npz``) and plotted
again later; a .tlog can be plotted too, its positions judged against the mission.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .plan import Link, Plan
from .report import History


@dataclass(frozen=True)
class PlotAvoidance:
    """Of a plan's avoidance, what panel (d) draws: whether it flew, and its d_min."""
    enabled: bool
    d_min_m: float


@dataclass(frozen=True)
class PlotSpec:
    """What the panels need of a plan: ids, orbits, links with their set-points, d_min."""
    ids: tuple[int, ...]
    orbit_m: np.ndarray
    links: tuple[Link, ...]
    avoidance: PlotAvoidance

    @classmethod
    def from_plan(cls, plan: Plan) -> "PlotSpec":
        return cls(plan.ids, plan.orbit_m, plan.links,
                   PlotAvoidance(enabled=plan.avoidance.enabled, d_min_m=plan.avoidance.d_min_m))

    def to_json(self) -> str:
        return json.dumps({"ids": list(self.ids), "orbit_m": self.orbit_m.tolist(),
                           "links": [l.__dict__ for l in self.links],
                           "avoidance": {"enabled": self.avoidance.enabled, "d_min_m": self.avoidance.d_min_m}})

    @classmethod
    def from_json(cls, text: str) -> "PlotSpec":
        d = json.loads(text)
        return cls(tuple(d["ids"]), np.array(d["orbit_m"]), tuple(Link(**l) for l in d["links"]),
                   PlotAvoidance(**d["avoidance"]))


def history_path(report_path: str | Path) -> Path:
    """Where a report's history is kept: R.json -> R.history.npz."""
    p = Path(report_path)
    return p.with_name(p.stem + ".history.npz")


def save_history(path: str | Path, history: History, plan: Plan) -> None:
    save_arrays(path, history.arrays(plan), PlotSpec.from_plan(plan))


def save_arrays(path: str | Path, arrays: dict[str, np.ndarray], spec: PlotSpec) -> None:
    """Written atomically, as the report is: a run killed while writing keeps the last whole one."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    kept: dict[str, Any] = dict(arrays)  # Any: numpy's stub would take one for allow_pickle
    with open(tmp, "wb") as f:  # a file object: savez would add .npz to a name without it
        np.savez_compressed(f, spec=np.array(spec.to_json()), **kept)
    tmp.replace(path)


def load_history(path: str | Path) -> tuple[dict[str, np.ndarray], PlotSpec]:
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files if k != "spec"}
        return arrays, PlotSpec.from_json(str(data["spec"]))


def plot_run(history: History, plan: Plan, report: dict, path: str | Path) -> None:
    """Trajectories, range, final formation, link distance and angle, u_c over time."""
    plot_arrays(history.arrays(plan), PlotSpec.from_plan(plan), report, path)


def plot_arrays(h: dict[str, np.ndarray], plan: PlotSpec, report: dict, path: str | Path) -> None:
    """The panels from history arrays (see :class:`History`)."""
    import matplotlib
    matplotlib.use("Agg")  # files only: no display on ground-station servers or CI
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(15, 9))
    title = f"{report['mission']} ({report['mode']})"
    if report.get("settle_time_s") is not None:
        title += f", settled at {report['settle_time_s']:.1f} s"
    fig.suptitle(title)
    # the links judged; all of them if none is (all-to-all pairs)
    shown = [k for k, l in enumerate(plan.links) if l.check != "none"] or list(range(len(plan.links)))
    _trajectories(ax[0, 0], h, plan)
    _ranges(ax[0, 1], h, plan)
    _final_formation(ax[0, 2], h, plan)
    _separations(ax[1, 0], h, plan, shown)
    _angles(ax[1, 1], h, plan, shown)
    _formation_control(ax[1, 2], h, plan, report)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)


def _link_name(link: Link) -> str:
    return f"{link.seeker_id}->{link.sought_id}"


def _trajectories(a: Any, h: dict[str, np.ndarray], plan: PlotSpec) -> None:
    """(a): every vehicle's track and the target's."""
    for k, vid in enumerate(plan.ids):
        a.plot(h["x_m"][:, k], h["y_m"][:, k], lw=0.6, label=str(vid))
    a.plot(h["target_x_m"], h["target_y_m"], "k--", lw=1.2, label="target")
    a.set(title="(a) 2D trajectories", xlabel="east (m)", ylabel="north (m)", aspect="equal")
    a.legend(fontsize=7, ncol=2)


def _ranges(a: Any, h: dict[str, np.ndarray], plan: PlotSpec) -> None:
    """(b): each vehicle's range to the target against its orbit."""
    for k, vid in enumerate(plan.ids):
        a.plot(h["t_s"], h["range_m"][:, k], lw=0.8, label=str(vid))
    for r in sorted(set(plan.orbit_m)):
        a.axhline(r, color="grey", ls=":", lw=0.8)
    a.set(title="(b) 2D range to target", xlabel="t (s)", ylabel="range (m)",
          ylim=(0, 2.5 * float(plan.orbit_m.max())))


def _final_formation(a: Any, h: dict[str, np.ndarray], plan: PlotSpec) -> None:
    """(c): the vehicles at the end on their orbits, an arrow from each seeker to whom it seeks."""
    ids = plan.ids
    tx, ty = h["target_x_m"][-1], h["target_y_m"][-1]
    for r in sorted(set(plan.orbit_m)):
        c = np.linspace(0, 2 * np.pi, 200)
        a.plot(tx + r * np.sin(c), ty + r * np.cos(c), color="grey", lw=0.6)
    a.plot(tx, ty, "k+", ms=10)
    for k, vid in enumerate(ids):
        a.plot(h["x_m"][-1, k], h["y_m"][-1, k], "o")
        a.annotate(str(vid), (h["x_m"][-1, k], h["y_m"][-1, k]), fontsize=8,
                   xytext=(3, 3), textcoords="offset points")
    for l in plan.links:
        i, j = ids.index(l.seeker_id), ids.index(l.sought_id)
        a.annotate("", xy=(h["x_m"][-1, j], h["y_m"][-1, j]), xytext=(h["x_m"][-1, i], h["y_m"][-1, i]),
                   arrowprops=dict(arrowstyle="->", color="tab:grey", lw=0.6))
    a.set(title="(c) formation at the end (arrows: seeks)", aspect="equal")


def _separations(a: Any, h: dict[str, np.ndarray], plan: PlotSpec, shown: list[int]) -> None:
    """(d): each shown link's distance, the closest pair, and d_min when avoidance flew."""
    t = h["t_s"]
    for k in shown:
        a.plot(t, h["link_distance_m"][:, k], lw=0.8, label=_link_name(plan.links[k]))
    a.plot(t, h["min_separation_m"], "k:", lw=0.8, label="min sep.")
    if plan.avoidance.enabled:
        a.axhline(plan.avoidance.d_min_m, color="r", ls="--", lw=0.8, label="d_min")
    a.set(title="(d) separation distance", xlabel="t (s)", ylabel="m",
          ylim=(0, max(3 * float(np.nanmax([l.intended_distance_m or 10 for l in plan.links] or [10.0])), 1)))
    a.legend(fontsize=7, ncol=2)


def _angles(a: Any, h: dict[str, np.ndarray], plan: PlotSpec, shown: list[int]) -> None:
    """(e): each shown link's separation angle at the target."""
    for k in shown:
        ref = plan.links[k].intended_angle_deg
        values = h["link_angle_deg"][:, k]
        if ref is not None:  # around its set-point, so a 0 deg line does not flip to 360
            values = ref + (values - ref + 180.0) % 360.0 - 180.0
        a.plot(h["t_s"], values, lw=0.8, label=_link_name(plan.links[k]))
    a.set(title="(e) separation angle at the target", xlabel="t (s)", ylabel="deg")


def _formation_control(a: Any, h: dict[str, np.ndarray], plan: PlotSpec, report: dict) -> None:
    """(f): each vehicle's formation yaw rate u_c, and the largest avoidance one when it flew."""
    t = h["t_s"]
    for k, vid in enumerate(plan.ids):
        a.plot(t, h["formation_rps"][:, k], lw=0.6, label=str(vid))
    if plan.avoidance.enabled:
        a.plot(t, np.abs(h["avoidance_rps"]).max(axis=1), "r", lw=0.6, label="max |u_a|")
    a.set(title="(f) formation control u_c" + (" (not in a .tlog)" if report.get("mode") == "replay" else ""),
          xlabel="t (s)", ylabel="rad/s")
