"""The place stages of an episode, once the object is held up: look at it again, correct the place,
carry it, look once more at the pre-place pose, lower it and score; or, under the anchors'
``teleport`` protocol, put the object at the commanded place in the commanded relation and score it
there.

The closed loop (:class:`~useek.sim.settings.ClosedLoopSettings`) looks with the method's own
perception at the held object (:func:`~useek.sim.observation.observe_held`: rendered frames and
the joint state only) and corrects the place by :func:`~useek.manipulation.correction.look_again`.
Ground truth is read only by the diagnostics (how far the commanded place is from the exact one)
and the score.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from useek.geometry.transforms import invert_transform, make_transform, pose_error
from useek.manipulation.correction import InHandRelation, hand_T_frame, look_again
from useek.manipulation.imitation import GraspTransfer
from useek.sim.grasping import ChosenGrasp, Lifted
from useek.sim.scoring import score_at_place_pose, score_placement
from useek.sim.tasks import TaskSpec

#: The episode's scoring protocols: the place executed by the arm (ours, the headline), or the
#: object teleported to the commanded place in the commanded relation once the grasp has lifted it
#: (NDF's evaluation, "place [teleport]"), which assumes no slip in the hand.
PROTOCOLS = ("executed", "teleport")


@dataclass
class PlaceStage:
    """What the place stages act on and read.

    Attributes:
        target: the target's ground-truth keypoints and surface (scoring only).
        target_cloud: what the method saw of the target (for a recorded look).
        target_pose: the object's true target pose when the target is the picked instance (the
            exact-place diagnostics), else None.
        cloud: the cloud the method saw before the grasp (world); its centroid and its largest
            distance from it say where the hand cameras aim (carried by the hand) and how far
            they stand; the ``track`` estimate registers it onto the in-hand cloud.
        seed: the sensing seed of the looks (one stream per look).
    """

    panda: object
    scene: object
    obj: object
    cfg: object
    task: TaskSpec
    recorder: object
    result: object
    target: tuple
    target_cloud: np.ndarray
    target_pose: np.ndarray | None
    cloud: np.ndarray
    seed: tuple[int, ...]

    @property
    def client(self):
        return self.scene.client

    @property
    def centroid(self) -> np.ndarray:
        return self.cloud.mean(axis=0)

    @property
    def radius(self) -> float:
        return float(np.linalg.norm(self.cloud - self.centroid, axis=1).max())


def _tracked_frame(stage: PlaceStage, grasp: ChosenGrasp, relation: InHandRelation, hand: np.ndarray, cloud: np.ndarray) -> tuple[np.ndarray, float]:
    """The ``track`` estimate: the cloud seen before the grasp, moved as the assumed relation says
    the object moved, registered onto the in-hand ``cloud``; ``(frame now, seconds)``."""
    import time

    from useek.geometry.icp import trimmed_icp

    start = time.perf_counter()
    motion = hand @ relation.hand_T_frame @ invert_transform(grasp.frame)  # the object then -> now, as assumed
    predicted = stage.cloud @ motion[:3, :3].T + motion[:3, 3]
    fit = trimmed_icp(predicted, cloud)
    return fit.transform @ motion @ grasp.frame, time.perf_counter() - start


def _look(stage: PlaceStage, grasp: ChosenGrasp, relation: InHandRelation, name: str, index: int) -> InHandRelation:
    """One look at the held object; the relation the place assumes afterwards (unchanged when the
    look finds no object or no frame, or sees no motion beyond the tolerances). The look is
    recorded in ``result.looks``."""
    from useek.sim.observation import observe_held

    loop = stage.cfg.execution.closed_loop
    hand = stage.panda.ee_pose()
    centre = hand @ relation.hand_T_frame @ invert_transform(grasp.frame)
    expected = centre[:3, :3] @ stage.centroid + centre[:3, 3]
    record: dict = {"look": name}
    stage.result.looks.append(record)
    truth = stage.obj.world_keypoints(stage.client)
    try:
        view = observe_held(stage.scene, stage.panda, stage.obj.body, stage.cfg, np.random.default_rng([*stage.seed, index]), expected, stage.radius)
        if loop.estimate == "track":
            frame, seconds = _tracked_frame(stage, grasp, relation, view.hand, view.cloud)
        else:
            frame, seconds = grasp.method.frame(view.cloud, truth)
    except ValueError as exc:  # SceneError, FrameError: nothing usable seen; the place stays as it was
        record["error"] = str(exc)
        return relation
    stage.result.reperception_s += seconds
    grasped = InHandRelation.at_grasp(grasp.frame, grasp.pick)
    outcome = look_again(relation, frame, view.hand, name, loop.tolerance_m, loop.tolerance_rad, grasped, loop.max_slip_m, loop.max_slip_rad)
    record.update(points=view.points, seconds=seconds, moved_m=outcome.moved_m, moved_rad=outcome.moved_rad, corrected=outcome.corrected)
    if outcome.implausible:
        record["implausible"] = True
    if loop.measure_occlusion and index == 0:
        _measure_occlusion(stage, grasp, view, frame, truth, expected, index)
    if stage.cfg.record_look is not None and index == 0:
        _record_look(stage, grasp, view, InHandRelation(hand_T_frame(frame, view.hand), name))
    return outcome.relation


def _record_look(stage: PlaceStage, grasp: ChosenGrasp, view, seen: InHandRelation) -> None:
    """Write the look for ``useek place`` (:func:`~useek.sim.observation.record_look`), with the
    place this look's observed relation gives (what ``useek place`` computes from the same
    frames, whatever the tolerances decided) and, for the picked instance, the exact one."""
    from useek.sim.observation import record_look

    body = stage.obj.pose(stage.client)
    truth = {
        "category": stage.cfg.category, "instance": stage.cfg.instance_model, "episode": stage.cfg.episode, "method": stage.cfg.method,
        "model": stage.cfg.model or stage.cfg.category, "perception": stage.cfg.perception, "hand_pose": view.hand.tolist(), "object_pose": body.tolist(),
        "episode_place": seen.place(grasp.target_frame, view.hand).tolist(),
        "exact_place": None if stage.target_pose is None else (stage.target_pose @ invert_transform(body) @ view.hand).tolist(),
    }
    o = grasp.origin
    record_look(Path(stage.cfg.record_look), view, stage.panda.joint_state(), o.cloud, o.gripper, o.keypoints or {}, stage.target_cloud, truth)


def _measure_occlusion(stage: PlaceStage, grasp: ChosenGrasp, view, frame: np.ndarray, truth, expected: np.ndarray, index: int) -> None:
    """The diagnostic of :class:`~useek.sim.settings.ClosedLoopSettings.measure_occlusion`: the same
    look with the robot out of sight (same cameras, same sensor noise), and how far the fingers
    moved the frame and, for keypoint methods, the keypoints."""
    from useek.sim.observation import observe_held

    r = stage.result
    try:
        clear = observe_held(stage.scene, stage.panda, stage.obj.body, stage.cfg, np.random.default_rng([*stage.seed, index]), expected, stage.radius, robot_in_view=False)
        clear_frame, _ = grasp.method.frame(clear.cloud, truth)
    except ValueError:
        return
    r.occlusion_hidden = float(1.0 - view.points / max(clear.points, 1))
    r.occlusion_frame_m, r.occlusion_frame_rad = pose_error(frame, clear_frame)
    keypoints = getattr(grasp.method, "keypoints", None)
    if keypoints is not None:
        seen, unseen = keypoints(view.cloud, truth), keypoints(clear.cloud, truth)
        r.occlusion_keypoint_m = float(max(np.linalg.norm(np.asarray(seen[k]) - np.asarray(unseen[k])) for k in seen))


def _reach_place(stage: PlaceStage, place: np.ndarray, q_from: np.ndarray):
    """``(carry path, descent)`` to ``place``: IK at the pre-place pose (held object free of the
    table), a planned carry with the object in the hand and a straight descent.

    Raises:
        IKError, PlanningError: unreachable.
    """
    panda, s = stage.panda, stage.panda.settings
    pre_place = make_transform(place[:3, :3], place[:3, 3] + [0, 0, s.place_clearance])
    free_held = panda.collision_checker([stage.scene.table], held=stage.obj.body)
    q_preplace = panda.inverse(pre_place, seed_q=q_from, is_free=free_held)
    plan = panda.plan(q_preplace, [stage.scene.table], held=stage.obj.body)
    stage.result.planning_s += plan.seconds
    return plan.path, panda.cartesian_path(q_preplace, place)


def place_and_score(stage: PlaceStage, grasp: ChosenGrasp, lifted: Lifted) -> None:
    """Executed protocol: (closed loop) look at the held object and correct the place; carry the
    object to the pre-place pose (planned with it in the hand); (closed loop) look again and
    correct if it moved; lower it in a straight line to the place pose; score its ground-truth
    frame against the target's. A corrected place that the arm cannot reach falls back to the
    open-loop place (``result.place_source`` says which was executed)."""
    from useek.sim.panda import IKError
    from useek.sim.planner import PlanningError

    panda, result, loop = stage.panda, stage.result, stage.cfg.execution.closed_loop
    relation = open_loop = InHandRelation.at_grasp(grasp.frame, grasp.pick)
    if stage.target_pose is not None:  # the method's place error before any slip or correction
        exact = stage.target_pose @ invert_transform(lifted.body_at_grasp) @ grasp.pick
        result.place_offset_m, result.place_offset_rad = pose_error(open_loop.place(grasp.target_frame, grasp.pick), exact)
    if loop.enabled:
        stage.recorder.phase("looking at the object in the hand")
        relation = _look(stage, grasp, relation, "lifted", 0)
    try:
        try:
            carry, descent = _reach_place(stage, relation.place(grasp.target_frame, panda.ee_pose()), lifted.q)
        except (IKError, PlanningError):
            if relation is open_loop:
                raise
            relation = InHandRelation(open_loop.hand_T_frame, "grasp (corrected place unreachable)")
            carry, descent = _reach_place(stage, relation.place(grasp.target_frame, panda.ee_pose()), lifted.q)
    except IKError:
        result.failure = "ik (place)"
        return
    except PlanningError:
        result.failure = "planning (place)"
        return
    stage.recorder.phase("carrying to the place pose")
    panda.follow(carry, 0.0, holding=True)
    if loop.enabled and loop.pre_place_look:
        before = relation
        relation = _look(stage, grasp, relation, "pre-place", 1)
        if relation is not before:
            try:
                descent = panda.cartesian_path(panda.joints(), relation.place(grasp.target_frame, panda.ee_pose()))
            except IKError:
                relation = before
                result.looks[-1]["unreachable"] = True
    result.place_source = relation.source
    if stage.target_pose is not None:  # the executed place against the exact one for the true relation now
        hand, body = panda.ee_pose(), stage.obj.pose(stage.client)
        exact = stage.target_pose @ invert_transform(body) @ hand
        result.final_place_offset_m, result.final_place_offset_rad = pose_error(relation.place(grasp.target_frame, hand), exact)
    panda.follow(descent, 0.0, holding=True)
    stage.recorder.snap(stage.scene, "at the place pose")
    result.slip_carry_m, result.slip_carry_rad = pose_error(panda.hand_T_body(stage.obj.body), lifted.hand_T_body)
    c = stage.client
    score_at_place_pose(
        panda.finger_contacts(stage.obj.body), stage.obj.world_keypoints(c), stage.obj.world_surface(c), stage.target, stage.task, stage.cfg.category, result, stage.obj.symmetry
    )


def teleport_and_score(stage: PlaceStage, grasp: ChosenGrasp, lifted: Lifted) -> None:
    """Teleport protocol (NDF's "place [teleport]"): once the grasp has lifted the object, the arm
    opens and steps back, and the object is put at the commanded (open-loop) place in the
    relation the commanded grasp assumed, ``place @ inv(pick) @ object at the grasp``, held there
    by a support (the tasks' targets stand in free space, so holding it is what "stable" means
    here), and scored. Slip in the hand and the arm's reach play no part."""
    from useek.sim.panda import REST_POSE
    from useek.sim.scene import pose_to_pybullet

    place = GraspTransfer.place(grasp.target_frame, grasp.frame, grasp.pick)
    body = place @ invert_transform(grasp.pick) @ lifted.body_at_grasp
    if stage.target_pose is not None:
        exact = stage.target_pose @ invert_transform(lifted.body_at_grasp) @ grasp.pick
        stage.result.place_offset_m, stage.result.place_offset_rad = pose_error(place, exact)
    stage.panda.reset(REST_POSE)
    stage.client.resetBasePositionAndOrientation(stage.obj.body, *pose_to_pybullet(body))
    stage.client.resetBaseVelocity(stage.obj.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    stage.scene.release(stage.obj)  # a support taken before (if any) would put it back where it was
    stage.scene.hold(stage.obj)
    stage.scene.step(stage.panda.settings.settle_steps)
    stage.recorder.snap(stage.scene, "teleported to the commanded place")
    stage.result.place_source = "teleported"
    c = stage.client
    score_placement(stage.obj.world_keypoints(c), stage.obj.world_surface(c), stage.target, stage.task, stage.cfg.category, stage.result, stage.obj.symmetry)


__all__ = ["PROTOCOLS", "PlaceStage", "place_and_score", "teleport_and_score"]
