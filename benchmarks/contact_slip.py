"""Slip of a held object before and after the contact tuning, on the same oracle episodes.

For each task, the same feasible oracle episodes run with the untuned contact model
(``useek.sim.settings.UNTUNED_CONTACT``: finger pads with a fifth of the spinning friction, no
friction anchors) and with the default (tuned) one. Slip is the object's motion in the hand
(``hand_T_object``) from closing the fingers to the end of the lift and to the place pose.

    python benchmarks/contact_slip.py --data data/procedural --episodes 20 --out docs/results/contact_slip
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

MODELS = ("untuned", "tuned")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/procedural"))
    parser.add_argument("--categories", default="airplane,guitar,knife,mug")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("docs/results/contact_slip"))
    args = parser.parse_args()

    from useek.provenance import script_provenance
    from useek.sim.runner import plan_episodes, run_episodes
    from useek.sim.settings import UNTUNED_CONTACT, ContactSettings, ExecutionSettings

    contacts = {"untuned": UNTUNED_CONTACT, "tuned": ContactSettings()}
    results: dict = {**script_provenance(sys.argv), "episodes": args.episodes, "seed": args.seed, "contact": {}, "categories": {}}
    for name, contact in contacts.items():
        results["contact"][name] = contact.__dict__.copy()
    for category in args.categories.split(","):
        base = plan_episodes(category, "oracle", args.data, args.episodes, args.seed)
        results["categories"][category] = {}
        for name in MODELS:
            configs = [replace(c, execution=ExecutionSettings(contact=contacts[name])) for c in base]
            summary = run_episodes(configs, args.out / category / name, args.workers, progress=False)
            results["categories"][category][name] = summary
            print(category, name, json.dumps({k: summary[k] for k in ("grasp_success", "overall_success", "median_slip_lift_m", "median_slip_carry_rad")}), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")

    def mm(v):
        return "-" if v is None else f"{1000 * v:.1f}"

    def rad(v):
        return "-" if v is None else f"{v:.3f}"

    lines = [
        "# Slip in the hand: the contact model before and after tuning",
        "",
        f"Command: `{results['command']}`",
        "",
        f"The same {args.episodes} feasible oracle episodes per task (seed {args.seed}) with each contact model. Slip: median motion of the object in the hand from closing the fingers to the end of the lift, and to the place pose.",
        "",
        "| task | contact | grasp | overall | slip at lift (mm / rad) | slip at place (mm / rad) | failures |",
        "|---|---|---|---|---|---|---|",
    ]
    for category, per in results["categories"].items():
        for name, s in per.items():
            fails = ", ".join(f"{k} {v}" for k, v in s["failures"].items() if k != "none")
            lines.append(
                f"| {category} | {name} | {s['grasp_success']:.2f} | {s['overall_success']:.2f} | {mm(s['median_slip_lift_m'])} / {rad(s['median_slip_lift_rad'])} | "
                f"{mm(s['median_slip_carry_m'])} / {rad(s['median_slip_carry_rad'])} | {fails} |"
            )
    lines += ["", "Contact models (PyBullet coefficients; friction combines by product):", ""]
    for name, c in results["contact"].items():
        lines.append(f"- {name}: " + ", ".join(f"{k} {v}" for k, v in c.items()))
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
