"""The node graphs' start-up order and peer waits, shared by ``hydro launch`` and the ROS 2
launch files (plain data: the launch files import it without the node packages' deps).

A node with a wait spec (``HYDRO_WAIT``) starts ticking only once each of its endpoints has
matched that many peers (``w:/topic=N``: N readers of its writer; ``r:/topic=N``: N writers
for its reader), so the valve side, which is the clock, starts when every controller and the
recorder listen, and the bag holds every sample.
"""

from __future__ import annotations

__all__ = [
    "CONTROLLERS",
    "EMULATOR",
    "RIG_GRAPH",
    "SIM_GRAPH",
    "VALVE_SIDE_WAIT",
    "VIEWER",
    "waits",
]

#: (node name, executable, wait spec); the recorder counts in every ``w:`` figure
CONTROLLERS: tuple[tuple[str, str, str], ...] = (
    ("recorder", "recorder", ""),
    ("balancer", "balancer", "w:/servo/force_ref=2;r:/rig/joint_states=1"),
    ("force_servo", "force_servo", "w:/valve/command=2;r:/rig/pressure/cap=1;r:/servo/force_ref=1"),
)
VALVE_SIDE_WAIT = (
    "w:/rig/pressure/cap=3;w:/rig/pressure/rod=3;w:/rig/joint_states=3;r:/valve/command=1"
)
SIM_GRAPH = (*CONTROLLERS, ("plant_sim", "plant_sim", VALVE_SIDE_WAIT))
RIG_GRAPH = (*CONTROLLERS, ("can_driver", "can_driver", VALVE_SIDE_WAIT))
#: the Foxglove viewer (``--view``): starts first, waits for no one, and nobody waits for it
VIEWER = ("viewer", "viewer", "")
#: the emulated rig starts first (it serves the CAN bus) and is the clock of the run
EMULATOR = ("rig_emulator", "rig_emulator", "")


def waits(spec: str, record: bool = True) -> str:
    """``spec`` for a graph with or without the recorder (which reads every topic)."""
    if record:
        return spec
    parts = []
    for part in filter(None, spec.split(";")):
        key, _, n = part.partition("=")
        parts.append(f"{key}={int(n) - 1 if key.startswith('w:') else int(n)}")
    return ";".join(parts)
