"""The commissioning study: identify the SIL plant from experiment bags as a rig engineer
would, and check the fit against the plant's true values (docs/commissioning.md).

For the plant as configured and for a perturbed plant (set on the plant only): a locked
chirp and the balance experiment, ``hydro identify`` on both bags, the errors against the
plant's truth (Table II x ``valve_flow_gain_scale``; the plant's own bulk moduli), then a
chirp with the overlay applied re-identified (consistency), and the pendulum demo on the
plant with the servo on Table II and on the overlay. Optionally the same experiments on the
emulated CAN rig in real time (``--graph rig --emulate``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..setups import load_setup
from .excite import run_experiment, run_experiment_dds
from .fit_bag import fit_bags, fit_summary, overlay_text
from .runs import run_pendulum

__all__ = ["PERTURBED_PLANT", "commissioning_study", "plant_truth"]

#: the perturbed rig of docs/commissioning.md: stiffer-than-rubber hose, a larger valve
PERTURBED_PLANT: dict[str, float] = {"cap_bulk_modulus_pa": 1.12e8, "valve_flow_gain_scale": 1.35}
_KEYS = ("cap_bulk_modulus_pa", "rod_bulk_modulus_pa", "cap_flow_gain", "rod_flow_gain")


def plant_truth(plant: Mapping[str, Any]) -> dict[str, float]:
    """The plant's true b+-, Cc+- from its parameters."""
    scale = float(plant["valve_flow_gain_scale"])
    return {
        "cap_bulk_modulus_pa": float(plant["cap_bulk_modulus_pa"]),
        "rod_bulk_modulus_pa": float(plant["rod_bulk_modulus_pa"]),
        "cap_flow_gain": float(plant["cap_flow_gain"]) * scale,
        "rod_flow_gain": float(plant["rod_flow_gain"]) * scale,
    }


def _errors(identified: Mapping[str, float], truth: Mapping[str, float]) -> dict[str, float]:
    return {k: identified[k] / truth[k] - 1.0 for k in _KEYS if k in identified}


def _within_twice(errors: Mapping[str, float], bound: Mapping[str, float]) -> dict[str, bool]:
    """Per parameter: ``|error| <= 2 bound``."""
    return {k: abs(e) <= 2.0 * bound[k] for k, e in errors.items()}


def _pendulum(out: Path, plant: Mapping[str, Any], params: Any) -> dict[str, Any]:
    res = run_pendulum(out, overrides={"plant_sim": dict(plant)}, params=params)
    s = res.summary
    return {k: s.get(k) for k in ("balanced", "settle_time_s", "oscillations", "max_abs_piston_m")}


def _identify(out: Path, bags: list[Path]) -> tuple[dict[str, Any], Path]:
    fit = fit_bags(bags)
    overlay = out / "fit.yaml"
    overlay.write_text(overlay_text(fit))
    return fit_summary(fit), overlay


def _lockstep_pair(d: Path, plant: Mapping[str, Any]) -> dict[str, Any]:
    """A locked chirp and the balance experiment in lockstep, fitted together."""
    ov = {"plant_sim": dict(plant)}
    chirp = run_experiment(d / "chirp", "chirp", True, ov).bag
    bal = run_experiment(d / "balance", "balance", False, ov).bag
    return fit_summary(fit_bags([chirp, bal]))


def commissioning_study(
    out: Path,
    say: Callable[[str], None] = print,
    realtime: bool = True,
    other_seeds: Sequence[int] = (2, 3),
) -> dict[str, Any]:
    """Run the study into ``out``; returns the figures (JSON-ready). ``other_seeds``: the
    lockstep pair again with these sensor-noise seeds of the plant, for the spread of the
    lockstep errors (the real-time runs use the configured seed)."""
    out = Path(out)
    base = load_setup(None)
    res: dict[str, Any] = {}
    cases: dict[str, dict[str, float]] = {"configured": {}, "perturbed": dict(PERTURBED_PLANT)}
    for name, plant in cases.items():
        d = out / name
        ov = {"plant_sim": plant}
        say(f"{name}: chirp (locked) and balance (free) in lockstep")
        chirp = run_experiment(d / "chirp", "chirp", True, ov).bag
        bal = run_experiment(d / "balance", "balance", False, ov).bag
        truth = plant_truth({**base.values["plant_sim"], **plant})
        summary, overlay = _identify(d, [chirp, bal])
        against_t2 = fit_summary(fit_bags([chirp]))
        say(f"{name}: a chirp with the overlay applied, re-identified")
        again = run_experiment(d / "chirp_overlay", "chirp", True, ov, [base.path, overlay]).bag
        re_fit = fit_summary(fit_bags([again]))
        say(f"{name}: the pendulum demo, servo on Table II and on the overlay")
        case: dict[str, Any] = {
            "plant": plant,
            "truth": truth,
            "identified": summary["identified"],
            "errors": _errors(summary["identified"], truth),
            "u3_against_table2": against_t2.get("u3"),
            "u1_against_table2": against_t2.get("u1"),
            "u3_against_identified": summary.get("u3"),
            "u3_reidentified_with_overlay": re_fit.get("u3"),
            "pendulum_table2": _pendulum(d / "pendulum_table2", plant, None),
            "pendulum_overlay": _pendulum(d / "pendulum_overlay", plant, [base.path, overlay]),
        }
        if realtime:
            say(f"{name}: chirp and balance on the emulated CAN rig in real time")
            rt = d / "rig"
            bags = []
            for exp, locked in (("chirp", True), ("balance", False)):
                r = run_experiment_dds(rt / exp, exp, locked, ov, say=say, valve="rig-emulated")
                case[f"rig_{exp}_aborted"] = r.report["aborted"]
                bags.append(r.bag)
            rt_summary, _ = _identify(rt, bags)
            case["rig_identified"] = rt_summary["identified"]
            case["rig_errors"] = _errors(rt_summary["identified"], truth)
            case["rig_u1_against_identified"] = rt_summary.get("u1")
            case["rig_u3_against_identified"] = rt_summary.get("u3")
        seed = int(base.values["plant_sim"]["seed"])
        by_seed = {seed: case["errors"]}
        for other in other_seeds:
            say(f"{name}: the lockstep pair with sensor-noise seed {other}")
            fit = _lockstep_pair(d / f"seed{other}", {**plant, "seed": other})
            by_seed[other] = _errors(fit["identified"], truth)
        case["errors_by_seed"] = by_seed
        envelope = {k: max(abs(e[k]) for e in by_seed.values()) for k in case["errors"]}
        case["lockstep_error_envelope"] = envelope
        if realtime:
            # the real-time fit's criterion: each parameter within twice its lockstep error
            # (of the configured seed, and of the worst seed)
            seed_errors = {k: abs(e) for k, e in case["errors"].items()}
            case["rig_within_twice_lockstep"] = _within_twice(case["rig_errors"], seed_errors)
            case["rig_within_twice_lockstep_envelope"] = _within_twice(case["rig_errors"], envelope)
        case["u1_against_identified"] = summary.get("u1")
        res[name] = case
    return res
