"""The sources of frames measured on one recorded scene: a frames folder, a ROS 2 bag (MCAP and
sqlite3) and a RealSense rig of the same four 320x240 cameras. For each: the time to read the
scene (median of ``--repeats``), and the pick `useek grasp` gives from it (no masks), against the
folder's; then the size of the grasp's HTML view, by default and with ``--html-offline``.

    python benchmarks/frame_sources.py --data data/procedural --out docs/results/frame_sources
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any


def frame_sources_table(results: dict[str, Any]) -> str:
    lines = [
        "# Sources of frames: the same recorded scene as a folder, ROS 2 bags and a RealSense rig",
        "",
        f"Command: `{results['command']}`  ",
        f"Code version {results['code_version']}; one {results['category']} scene of four {results['width']}x{results['height']} cameras "
        f"(`useek sim record`, seed {results['seed']}, depth unit {results['depth_scale']} m), read {results['repeats']} times (median); the pick "
        "from each (`useek grasp`, no masks, the shipped student) against the folder's.",
        "",
        "| source | read s (median) | pick position offset (m) | pick rotation offset (rad) |",
        "|---|---|---|---|",
    ]
    for row in results["sources"]:
        lines.append(f"| {row['source']} | {row['read_s']:.4f} | {row['position_offset_m']:.2e} | {row['rotation_offset_rad']:.2e} |")
    lines += ["", "| HTML view of the grasp | bytes |", "|---|---|"]
    for name, size in results["html_bytes"].items():
        lines.append(f"| {name} | {size:,} |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/procedural"))
    parser.add_argument("--out", type=Path, default=Path("docs/results/frame_sources"))
    parser.add_argument("--category", default="airplane")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    import shutil

    from useek.geometry.transforms import pose_error
    from useek.perception.grasp import grasp_from_frames, grasp_html
    from useek.perception.ros2_bag import BagSelection, write_ros2_bag
    from useek.perception.frames import read_frames
    from useek.perception.sources import read_scene
    from useek.provenance import script_provenance
    from useek.sim.scene_keypoints import RIG_FILE, record_scenes

    depth_scale = 1e-4
    out = args.out
    rec = out / "recording"
    if rec.exists():
        shutil.rmtree(rec)
    record_scenes(args.category, args.data, rec, 1, distractors=0, seed=args.seed, depth_scale=depth_scale, formats=("frames", "ros2-bag", "realsense"))
    scene = rec / "scene_0000"
    write_ros2_bag(scene / "ros2_bag_sqlite3", read_frames(scene), depth_scale=depth_scale, storage="sqlite3")
    bag = BagSelection(depth_scale=depth_scale)
    demo = rec / "demo" / "demo.json"
    sources = [("frames folder", scene, None), ("ROS 2 bag (MCAP)", scene / "ros2_bag", bag), ("ROS 2 bag (sqlite3)", scene / "ros2_bag_sqlite3", bag),
               ("RealSense rig (recordings)", scene / RIG_FILE, None)]
    first = read_frames(scene)[0]
    results: dict[str, Any] = {
        **script_provenance(sys.argv if argv is None else ["benchmarks/frame_sources.py", *argv]), "category": args.category, "seed": args.seed,
        "repeats": args.repeats, "depth_scale": depth_scale, "width": first.intrinsics.width, "height": first.intrinsics.height, "sources": [], "html_bytes": {},
    }
    reference = None
    for name, path, selection in sources:
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            read_scene(path, selection)
            times.append(time.perf_counter() - start)
        grasp = grasp_from_frames(path, args.category, args.category, demo, use_masks=False, bag=selection)
        reference = reference if reference is not None else grasp
        position, rotation = pose_error(grasp.pick, reference.pick)
        results["sources"].append({"source": name, "read_s": statistics.median(times), "position_offset_m": position, "rotation_offset_rad": rotation})
    for name, offline in (("default (clouds thinned to 4000 points, plotly.js from its CDN)", False), ("--html-offline (plotly.js embedded)", True)):
        path = grasp_html(reference, out / "views" / f"grasp{'_offline' if offline else ''}.html", offline=offline)
        results["html_bytes"][name] = path.stat().st_size
    shutil.rmtree(rec)
    shutil.rmtree(out / "views")
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "table.md").write_text(frame_sources_table(results))
    print(frame_sources_table(results))


if __name__ == "__main__":
    main()
