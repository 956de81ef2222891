"""The node graphs' start-up order and peer waits, shared by ``hydro launch`` and the ROS 2
launch files (plain data: the launch files import it without the node packages' deps).

A node with a wait spec (``HYDRO_WAIT``) starts ticking only once each of its endpoints has
matched that many peers (``w:/topic=N``: N readers of its writer; ``r:/topic=N``: N writers
for its reader), so the valve side, which is the clock, starts when every controller and the
recorder listen, and the bag holds every sample.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = [
    "CONTAINER",
    "CONTAINER_WAIT",
    "CONTROLLERS",
    "EMULATOR",
    "RIG_GRAPH",
    "SIM_GRAPH",
    "VALVE_SIDE_WAIT",
    "VIEWER",
    "contained",
    "held_nodes",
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


#: ``--container`` / ``container:=true``: the process that holds the valve side, the servo and
#: the balancer (hydro_runtime.container); they talk in the process, so it waits only for the
#: recorder on each topic it writes
CONTAINER = "control"
CONTAINER_WAIT = (
    "w:/rig/pressure/cap=1;w:/rig/pressure/rod=1;w:/rig/joint_states=1;"
    "w:/valve/command=1;w:/servo/force_ref=1"
)
_CONTAINED = ("force_servo", "balancer")


def held_nodes(entry: tuple[str, str, str]) -> list[str]:
    """The nodes a graph entry's process runs: a container's arguments, else the entry's
    own name."""
    name, exe, _ = entry
    return exe.split()[1:] or [name]


def contained(
    graph: Sequence[tuple[str, str, str]],
    members: Sequence[str] = _CONTAINED,
    wait: str = CONTAINER_WAIT,
) -> list[tuple[str, str, str]]:
    """``graph`` (its valve side last) with the valve side and the ``members`` it has (the
    servo and the balancer) in one :data:`CONTAINER` process, the valve side first (it is
    the clock); the recorder, viewer and emulated rig stay processes of their own. The
    executable field carries the container's arguments: ``hydro_container plant_sim
    force_servo balancer``; ``wait``: the container's peer waits (the processes outside that
    read or write what it holds)."""
    *rest, (valve, _, _) = graph
    held = [valve, *(n for n, *_ in rest if n in members)]
    kept = [entry for entry in rest if entry[0] not in members]
    return [*kept, (CONTAINER, " ".join(["hydro_container", *held]), wait)]
