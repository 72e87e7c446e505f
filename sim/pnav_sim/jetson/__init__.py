"""The virtual Jetson AGX Xavier: power per rail and task latencies as functions of CPU/GPU clocks and load.

    with VirtualJetson(load_profile("donkey").section("jetson"), seed=1) as jetson:
        jetson.set_frequencies(1881.6, 828.75)       # or write its sysfs tree, as a DVFS backend does
        jetson.step(0.1, TaskSet(detector_rate_hz=3.0, yolo_wait_ms=100.0))
        jetson.rail_power_mw(); jetson.task_latency_ms("amcl"); jetson.tegrastats_line(datetime.now())
        jetson.delay_table()                           # dt1, dt2, dt3 (avg, worst) and P_ES, 7 x 6

Calibration (docs/virtual-jetson.md has the full table; FIGURES.md quotes the paper):
- Task costs: AMCL 40.608 ms at 3000 particles x 180 beams, local costmap 101.043 ms, local planner
  565.647 ms (the paper's SP latencies) at 2265.6 MHz; YOLOv3 150 ms GPU + 16 ms CPU at 1377 MHz,
  which makes 6 Hz back to back (the paper's top detection rate).
- The 13 rail constants (model.XAVIER_RAILS) are one weighted least-squares fit to: the GPU power table
  (16.91 .. 33.38 W, taken at 1881.6 MHz CPU, the top level below the 2.0 GHz peripheral jump), 36.5 W at
  6 Hz vs 26.8 W at 3 Hz detection (at 2265.6/1377 MHz), the SP and pNav per-rail powers of the
  evaluation (weakly) and an idle tegrastats line of a real Xavier (very weakly). The peripheral jump
  (SOC +0.59 W, SYS5V +0.86 W when a core runs above 2.0 GHz) and the SYS5V slope in f_gpu come out of it.
- The background load (2.5 cores at 2265.6 MHz: drivers, tf, the rest of ROS) is a profile knob;
  the fit hardly depends on it (k_cpu absorbs it).
"""

from pnav_sim.jetson.device import JetsonConfig, JetsonState, VirtualJetson
from pnav_sim.jetson.model import (
    PROFILED_CPU_MHZ,
    PROFILED_GPU_MHZ,
    RAILS,
    TASKS,
    Delays,
    Load,
    OperatingPoint,
    TaskSet,
    delay_table,
    operating_point,
)
from pnav_sim.jetson.sysfs import SysfsTree

__all__ = [
    "PROFILED_CPU_MHZ",
    "PROFILED_GPU_MHZ",
    "RAILS",
    "TASKS",
    "Delays",
    "JetsonConfig",
    "JetsonState",
    "Load",
    "OperatingPoint",
    "SysfsTree",
    "TaskSet",
    "VirtualJetson",
    "delay_table",
    "operating_point",
]
