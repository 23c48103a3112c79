"""``useek sim ...``: pick-and-place episodes, the perception study and the manipulation table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from useek.cli.common import (
    AllPoses,
    DepthNoise,
    ExecutorKind,
    RayAddress,
    ResumeEpisodes,
    InHandCameras,
    Dropout,
    NdfRuns,
    Perception,
    ProceduralMeshes,
    SimSeed,
    TaskCategories,
    Threads,
    TimeLimit,
    Workers,
    _command_line,
    _csv,
    _fail,
    _ndf_settings,
    _threads,
    console,
    sim_app,
)
from useek.provenance import provenance


@sim_app.command("evaluate")
def sim_evaluate(
    category: str = typer.Option("airplane", help="Task category (see useek.sim.tasks)."),
    method: str = typer.Option(
        "useek",
        help="useek (shipped student, task-frame rule), useek-fit (its keypoints fitted rigidly to the demo's), oracle (ground-truth keypoints), icp, ndf (Neural Descriptor Fields: the demo grasp's query cloud matched on both clouds; needs --model NDF_RUN), ndf-object (NDF with the object's pose from a query of its own points) or ndf-place-demo (NDF whose target cloud is matched against the demo object shown at a place pose).",
    ),
    episodes: int = typer.Option(100, min=1, help="Episodes (test instances, cycled)."),
    out: Path = typer.Option(..., help="Folder for episodes.jsonl and summary.json."),
    data: Path = typer.Option(
        Path("data/procedural"), help="Procedural data root with meshes (generated when a procedural category is absent; not needed with --scanned for other categories)."
    ),
    seed: SimSeed = 0,
    workers: Workers = 2,
    executor: ExecutorKind = "local",
    ray_address: RayAddress = None,
    resume: ResumeEpisodes = False,
    rerun: Optional[Path] = typer.Option(None, "--rerun", help="Write the first episode as a Rerun recording (.rrd; pip install rerun-sdk): the hand's path over time and each stage's name."),
    model: Optional[str] = typer.Option(None, help="--method useek: student name or run folder (default: the shipped one); an NDF --method (ndf, ndf-object, ndf-place-demo): the NDF run folder."),
    time_limit: TimeLimit = 60.0,
    depth_noise: DepthNoise = 0.0,
    dropout: Dropout = 0.0,
    ndf: Optional[str] = typer.Option(None, help="NDF optimisation as STARTS,QUERIES,ITERATIONS (default 4,200,150; the paper's 10,500,500), optionally followed by the gripper query box's half-extents BOX_X,BOX_Y,BOX_Z in metres, gripper frame (default 0.04,0.08,0.06)."),
    record: int = typer.Option(0, min=0, help="Record the first N episodes as OUT/episode_XXXX.gif (or .png strips, see --record-as)."),
    scanned: Optional[Path] = typer.Option(
        None,
        help="Run on declared objects whose folders are in this folder instead of procedural instances: by default the real scanned mug and cups "
        "(e.g. ../shared/data/scanned_objects, mug task); see --objects.",
    ),
    objects: Optional[Path] = typer.Option(
        None, help="With --scanned: a YAML file declaring the objects (format: useek.sim.scanned), or a shipped one by name: scanned (the default) or real (../shared/data/real_objects)."
    ),
    tasks: Optional[Path] = typer.Option(None, help="A YAML task file adding or overriding tasks (format of useek/sim/tasks.yaml)."),
    rules: Optional[Path] = typer.Option(None, help="A YAML frame-rule file adding or overriding rules (format of useek/manipulation/frame_rules.yaml)."),
    scanned_scale: float = typer.Option(1.0, min=0.1, max=2.0, help="Uniform scale of the scanned objects (the Panda's fingers open 8 cm)."),
    record_as: str = typer.Option("gif", help="gif (an animation) or png (a strip of the key moments)."),
    all_poses: AllPoses = False,
    perception: Perception = "segmentation",
    save_observations: int = typer.Option(
        0, min=0, help="Write what the method saw in the first N episodes (the demo, initial and target camera clouds, complete surfaces of both, true poses, ground-truth grasps) as OUT/observations/episode_XXXX.npz, to replay methods without physics."
    ),
    record_looks: int = typer.Option(
        0, min=0, help="Write the first look at the held object of the first N episodes as OUT/looks/episode_XXXX/ (held/ frames, joint_state.json, demo/, target.ply, truth.json): input for `useek place`."
    ),
    open_loop: bool = typer.Option(False, "--open-loop", help="Place from the commanded grasp, never looking at the held object (the benchmark before the closed loop)."),
    protocol: str = typer.Option("executed", help="executed (the arm carries and places the object) or teleport (NDF's: once lifted, the object is put at the commanded place in the commanded grasp's relation and scored there)."),
    in_hand_cameras: InHandCameras = "hand",
) -> None:
    """Run pick-and-place episodes: one scripted demo per grasp, unseen instances in random SE(3)
    poses observed by four depth cameras, grasps transferred by the method, planned (OMPL) and
    executed by a Franka Panda; the held object is looked at again after the lift and at the
    pre-place pose and the place corrected (unless --open-loop); writes per-episode results and
    the success summary. Poses are drawn until the ground-truth grasp is executable there, unless
    --all-poses."""
    from dataclasses import replace

    from useek.data.keypointnet import count_shapes
    from useek.sim.cameras import CameraSettings
    from useek.sim.runner import plan_episodes, run_episodes
    from useek.sim.tasks import task_spec

    from useek.sim.methods import METHODS, needs_ndf_run
    from useek.sim.runner import with_loop

    try:
        from useek.sim.episode import register_user_files

        register_user_files(None if tasks is None else str(tasks.resolve()), None if rules is None else str(rules.resolve()))
        task_spec(category)
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
        if needs_ndf_run(method) and model is None:
            raise ValueError(f"--method {method} needs --model NDF_RUN (train one with `useek ndf train`)")
        from useek.data.categories import procedural_categories

        if count_shapes(data, category, "test") == 0 and category in procedural_categories():
            from useek.data.synthetic.dataset import generate_dataset

            generate_dataset(category, 1000, data, seed=0)
        ndf_settings = _ndf_settings(ndf)
        camera = CameraSettings(depth_noise=depth_noise, dropout=dropout)
        if record_as not in ("gif", "png"):
            raise ValueError(f"--record-as must be gif or png, got {record_as!r}")
        configs = plan_episodes(
            category, method, data, episodes, seed, model, camera=camera, ndf_settings=ndf_settings, scanned_root=scanned, scanned_scale=scanned_scale,
            objects_file=objects, perception=perception,
        )
        configs = [replace(c, record=str(out / f"episode_{c.episode:04d}.{record_as}")) if c.episode < record else c for c in configs]
        configs = [replace(c, observations=str(out / "observations" / f"episode_{c.episode:04d}.npz")) if c.episode < save_observations else c for c in configs]
        configs = [replace(c, record_look=str(out / "looks" / f"episode_{c.episode:04d}")) if c.episode < record_looks else c for c in configs]
        if rerun is not None:
            if rerun.suffix != ".rrd":
                raise ValueError(f"--rerun {rerun}: a Rerun recording is a .rrd file")
            configs = [replace(c, rerun=str(rerun.resolve())) if i == 0 else c for i, c in enumerate(configs)]
        files = {"tasks_file": None if tasks is None else str(tasks.resolve()), "rules_file": None if rules is None else str(rules.resolve())}
        configs = [replace(c, all_poses=all_poses, **files) for c in configs]
        configs = with_loop(configs, not open_loop, protocol, in_hand_cameras)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    from useek.executors import make_executor

    with make_executor(executor, workers, ray_address) as pool:
        summary = run_episodes(configs, out, time_limit=time_limit, provenance={"command": _command_line(), **provenance()}, executor=pool, resume=resume)
    console.print_json(json.dumps({k: v for k, v in summary.items() if k != "packages"}))


@sim_app.command("perception")
def sim_perception(
    out: Path = typer.Option(..., help="Report folder: table.md, results.json, rows.jsonl."),
    categories: TaskCategories = "airplane,guitar,knife,mug",
    methods: str = typer.Option("useek,icp", help="Comma-separated methods compared with the oracle."),
    instances: int = typer.Option(50, min=1, help="Test instances per category."),
    data: ProceduralMeshes = Path("data/procedural"),
    seed: int = typer.Option(0, help="Seed of the poses and the sensor noise."),
    useek_model: Optional[str] = typer.Option(
        None, help="Student run folder for --methods useek and useek-fit, with {category} standing for the category (default: the shipped students)."
    ),
    ndf_runs: NdfRuns = None,
    depth_noise: DepthNoise = 0.0,
    dropout: Dropout = 0.0,
    threads: Threads = 1,
) -> None:
    """Grasp transfer without physics: each method's pick pose against the oracle's, on the
    cameras' partial clouds and on complete clouds of the same objects."""
    from useek.sim.cameras import CameraSettings
    from useek.sim.methods import needs_ndf_run
    from useek.sim.perception import PerceptionSettings, run_perception_study
    from useek.sim.tasks import task_spec

    _threads(threads)
    cats, chosen = _csv(categories), _csv(methods)
    models: dict[str, dict[str, str]] = {c: {} for c in cats}
    try:
        for c in cats:
            task_spec(c)
            if useek_model:
                models[c]["useek"] = models[c]["useek-fit"] = useek_model.replace("{category}", c)
            for method in filter(needs_ndf_run, chosen):
                if ndf_runs is None:
                    raise ValueError(f"--methods {method} needs --ndf-runs DIR")
                models[c][method] = str(ndf_runs / c)
        settings = PerceptionSettings(instances, seed, CameraSettings(depth_noise=depth_noise, dropout=dropout))
        results = run_perception_study(cats, chosen, data, out, settings, models, _command_line())
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    from useek.sim.perception import perception_table

    typer.echo(perception_table(results))


@sim_app.command("benchmark")
def sim_benchmark(
    out: Path = typer.Option(..., help="Report folder: table.md, results.json, per-run episode files."),
    categories: TaskCategories = "airplane",
    methods: str = typer.Option("oracle,useek,icp", help="Comma-separated methods."),
    episodes: int = typer.Option(100, min=1, help="Episodes per category and method."),
    data: ProceduralMeshes = Path("data/procedural"),
    seed: SimSeed = 0,
    workers: Workers = 2,
    executor: ExecutorKind = "local",
    ray_address: RayAddress = None,
    resume: ResumeEpisodes = False,
    time_limit: TimeLimit = 60.0,
    depth_noise: DepthNoise = 0.0,
    dropout: Dropout = 0.0,
    ndf_runs: NdfRuns = None,
    ndf: Optional[str] = typer.Option(None, help="NDF optimisation as STARTS,QUERIES,ITERATIONS (default 4,200,150), optionally followed by the gripper query box's half-extents BOX_X,BOX_Y,BOX_Z in metres (default 0.04,0.08,0.06)."),
    all_poses: AllPoses = False,
    perception: str = typer.Option(
        "segmentation", help="Comma-separated perceptions, each run on the same episodes: segmentation (PyBullet's buffer) and/or scene (no mask)."
    ),
    loop: str = typer.Option("closed", help="Comma-separated: closed (look at the held object and correct the place) and/or open (the place from the commanded grasp); each a row."),
    protocol: str = typer.Option("executed", help="Comma-separated: executed (the arm places it) and/or teleport (NDF's protocol: the lifted object put at the commanded place); each a row."),
    in_hand_cameras: InHandCameras = "hand",
) -> None:
    """The paper's manipulation table: every method on the same episodes, success rates with the
    paper's numbers beside ours. Episodes are feasible (the ground-truth grasp is executable)
    unless --all-poses. Rows per method: the executed protocol closed loop (the headline), open
    loop (--loop closed,open), and the teleport protocol (--protocol executed,teleport)."""
    from useek.sim.benchmark import run_manipulation_benchmark
    from useek.sim.cameras import CameraSettings
    from useek.sim.methods import METHODS
    from useek.sim.tasks import task_spec

    cats = _csv(categories)
    chosen = _csv(methods)
    try:
        for c in cats:
            task_spec(c)
        unknown = [m for m in chosen if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown methods {unknown}; known: {', '.join(METHODS)}")
        from useek.executors import make_executor

        pool = make_executor(executor, workers, ray_address)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    with pool:
        run_manipulation_benchmark(
            cats, chosen, data, out, episodes, seed, workers, time_limit, command=_command_line(),
            camera=CameraSettings(depth_noise=depth_noise, dropout=dropout),
            ndf_runs=ndf_runs,
            ndf_settings=_ndf_settings(ndf),
            all_poses=all_poses,
            perceptions=_csv(perception),
            loops=_csv(loop),
            protocols=_csv(protocol),
            in_hand_cameras=in_hand_cameras,
            executor=pool,
            resume=resume,
        )
    console.print((out / "table.md").read_text())


@sim_app.command("record")
def sim_record(
    out: Path = typer.Argument(..., help="Folder for scene_XXXX/ (one recorded scene each) and demo/."),
    category: str = typer.Option("airplane", help="Task category of the object."),
    scenes: int = typer.Option(10, min=1, help="Scenes (test instances, cycled)."),
    distractors: int = typer.Option(2, min=0, help="Other categories' test shapes standing on the table around the object."),
    data: ProceduralMeshes = Path("data/procedural"),
    seed: SimSeed = 0,
    depth_scale: float = typer.Option(1e-4, help="Metres per unit of the 16-bit depth PNGs (at most 0.001: 1 mm; at least the far plane / 65535)."),
    masks: bool = typer.Option(True, help="Also write the object's mask per camera (ground truth for comparisons; `useek grasp` uses masks it finds)."),
    depth_noise: DepthNoise = 0.0,
    dropout: Dropout = 0.0,
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace a recording already in OUT (its scenes and demo are removed first)."),
    format: str = typer.Option("frames", "--format", help="Comma-separated: frames (a frames folder per scene), ros2-bag (a ROS 2 bag, MCAP, in scene_XXXX/ros2_bag: 16UC1 depth in units of --depth-scale, TF, CameraInfo) and/or realsense (one RealSense recording per camera and the rig's calibration file, scene_XXXX/realsense/rig.json)."),
) -> None:
    """Record simulated scenes as depth frames (the format `useek grasp` reads): four 320x240
    corner cameras, the object in the task's random initial pose, distractors on the table; plus
    demo/ with the demo object and demo.json (its grasp and keypoints)."""
    from useek.sim.cameras import CameraSettings
    from useek.sim.scene_keypoints import record_scenes

    try:
        folders = record_scenes(
            category, data, out, scenes, distractors, seed, CameraSettings(depth_noise=depth_noise, dropout=dropout), depth_scale, masks, overwrite=overwrite,
            formats=tuple(f.strip() for f in format.split(",") if f.strip()),
        )
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    console.print(f"{len(folders)} scenes and the demo -> {out}")


@sim_app.command("scene-keypoints")
def sim_scene_keypoints(
    recorded: list[Path] = typer.Argument(..., help="Folders written by `useek sim record` (one per category, with masks)."),
    out: Path = typer.Option(..., help="Report folder: table.md, results.json, rows.jsonl."),
    threads: Threads = 1,
) -> None:
    """Keypoint mIoU on recorded scenes: the segmented cloud (masks) against the scene path
    (no mask: crop, support plane, clusters), with the scene path's per-step timing."""
    from useek.sim.scene_keypoints import keypoints_table, run_scene_keypoints

    _threads(threads)
    try:
        folders = {}
        for folder in recorded:
            truth = sorted(Path(folder).glob("scene_*/truth.json"))
            if not truth:
                raise ValueError(f"{folder} holds no recorded scene (scene_*/truth.json)")
            folders[json.loads(truth[0].read_text())["category"]] = folder
        results = run_scene_keypoints(folders, out, command=_command_line())
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    typer.echo(keypoints_table(results))


@sim_app.command("table")
def sim_table(
    results: Path = typer.Argument(..., help="A results.json written by `useek sim benchmark`."),
    check: bool = typer.Option(False, "--check", help="Do not write: exit 2 when table.md beside it differs from what results.json renders."),
) -> None:
    """Render table.md beside a benchmark's results.json again (after the report's format
    changed), or check that it is what results.json renders."""
    from useek.io import atomic_write_text, read_json
    from useek.sim.benchmark import manipulation_table

    text = manipulation_table(read_json(results))
    target = results.parent / "table.md"
    if check:
        if not target.is_file() or target.read_text() != text:
            _fail(f"{target} is not what {results} renders: run `useek sim table {results}`")
        console.print(f"{target} matches {results}")
        return
    atomic_write_text(target, text)
    console.print(f"{target} rendered from {results}")
