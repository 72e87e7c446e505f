"""The experiment's headline numbers from a short run: SP, SP+uDVFS and pNav for one loop each on the
default world (the TurtleBot Waffle in the TurtleBot3 world), in the rig, lock-step. pNav's total power
reduction over SP and over SP+uDVFS, its end-to-end latency and loop finish time against SP, the lowest
TTC of any case against t_d, the loops completed, and how fast the rig ran (simulated s per wall s).
`make experiment` is the full five-loop run of every case and world; this is one loop, so its figures
are noisier than the report's."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import Any

from pnav_hil.experiment.cases import parse_cases
from pnav_hil.experiment.paper import REDUCTION_OVER_SP_PCT, REDUCTION_OVER_SP_UDVFS_PCT, TARGETS
from pnav_hil.experiment.runner import ExperimentOptions, prepare_out_dir, run_experiment
from pnav_hil.experiment.tables import change_pct, power_reductions
from pnav_hil.experiment.worlds import resolve_world

CASES = "SP,SP+uDVFS,pNav"
SEED = 1


def run() -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory(prefix="pnav-bench-experiment-") as folder:
        out = prepare_out_dir(Path(folder) / "out", parse_cases(CASES))
        options = ExperimentOptions(parse_cases(CASES), 1, resolve_world("turtlebot3"), SEED, out)
        result = run_experiment(options, progress=lambda _: None)
    results = result.results
    for name in ("SP", "SP+uDVFS", "pNav"):
        if not math.isfinite(results[name].power_w["total"]):
            raise RuntimeError(f"{name}: no power was measured (the bag holds no readings)")
    reductions = power_reductions(results)
    sp, pnav = results["SP"], results["pNav"]
    finish = (
        change_pct(pnav.finish_time.avg, sp.finish_time.avg)
        if pnav.finish_time and sp.finish_time
        else math.nan
    )
    simulated_s = sum(r.window_s[1] for r in results.values())
    wall_s = sum(result.wall_s.values())
    lowest = min(r.ttc.min_all for r in results.values())
    t_d = max(r.t_d_s for r in results.values())
    return [
        {
            "name": "pNav total power below SP, 1 loop",
            "value": reductions["SP"],
            "unit": "%",
            "target": f">= {TARGETS.power_reduction_over_sp_pct:g}",
            "note": f"the paper: {REDUCTION_OVER_SP_PCT} %; "
            f"{pnav.power_w['total']:.2f} W vs {sp.power_w['total']:.2f} W",
        },
        {
            "name": "pNav total power below SP+uDVFS, 1 loop",
            "value": reductions["SP+uDVFS"],
            "unit": "%",
            "target": f">= {TARGETS.power_reduction_over_sp_udvfs_pct:g}",
            "note": f"the paper: {REDUCTION_OVER_SP_UDVFS_PCT} %",
        },
        {
            "name": "pNav end-to-end latency vs SP",
            "value": change_pct(pnav.latency_ms["End-to-end"], sp.latency_ms["End-to-end"]),
            "unit": "%",
            "target": f"<= +{TARGETS.latency_increase_max_pct:g}",
        },
        {
            "name": "pNav loop finish time vs SP",
            "value": finish,
            "unit": "%",
            "target": f"<= +{TARGETS.finish_time_increase_max_pct:g}",
        },
        {
            "name": "lowest measured TTC, any case",
            "value": lowest,
            "unit": "s",
            "target": f">= {t_d:g}",
            "note": "every TTC the agent computed (the paper's pNav: 0.71 s)",
        },
        {
            "name": "loops completed, 3 cases x 1",
            "value": sum(r.loops_completed for r in results.values()),
            "unit": "loops",
            "target": "= 3",
        },
        {
            "name": "experiment speed (rig, lock-step)",
            "value": simulated_s / wall_s if wall_s > 0 else math.nan,
            "unit": "sim s/wall s",
            "note": f"{simulated_s:.0f} simulated s in {wall_s:.0f} s wall, 3 cases",
        },
    ]
