"""The grasp stages of an episode: transfer every demo grasp to the observed cloud, choose the first
executable candidate, then approach, close, release the support and lift."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from useek.geometry.transforms import make_transform, pose_error
from useek.manipulation.imitation import approach_pose
from useek.sim.feasibility import HALF_TURN_Z, grasp_offset
from useek.sim.methods import target_frame_of
from useek.sim.settings import ExecutionSettings


@dataclass
class ChosenGrasp:
    """The grasp an episode executes: which demo and candidate, the poses it came from and the
    planned approach."""

    demo: str
    candidate: str
    pick: np.ndarray
    frame: np.ndarray  # the object's frame on the observed cloud
    target_frame: np.ndarray  # the frame the place brings the object to
    origin: object  # the DemoGrasp: its method looks at the held object again
    q_pre: np.ndarray
    approach: list  # joint path: current -> pre-grasp (planned)
    descent: list  # joint path: pre-grasp -> grasp (straight line)

    @property
    def method(self):
        return self.origin.method


@dataclass
class Lifted:
    """The object held up after the grasp: the arm's joints, the object's body pose in the hand
    when the fingers closed (ground truth, for the slip diagnostics) and its world pose then."""

    q: np.ndarray
    hand_T_body: np.ndarray
    body_at_grasp: np.ndarray


def local_offset(pick: np.ndarray, reference: np.ndarray) -> list[float]:
    """``pick`` in the frame of ``reference`` (or of its half-turn twin, whichever is nearer in
    angle): ``[x, y, z]`` of its origin (m; y is the closing axis, z the approach) then its
    rotation vector (rad), a diagnostic of which way a transferred grasp is off."""
    from scipy.spatial.transform import Rotation

    from useek.geometry.transforms import invert_transform, rotation_angle

    nearer = min((reference, reference @ HALF_TURN_Z), key=lambda r: rotation_angle(r[:3, :3].T @ pick[:3, :3]))
    rel = invert_transform(nearer) @ pick
    return [*rel[:3, 3].tolist(), *Rotation.from_matrix(rel[:3, :3]).as_rotvec().tolist()]


def grasp_candidates(pick: np.ndarray, settings: ExecutionSettings, rng: np.random.Generator) -> list[tuple[str, np.ndarray]]:
    """The transferred grasp, its half-turn twin, then ``settings.grasp_perturbations`` seeded
    variations of them: shifted along the closing (y) and approach (z) axes by up to
    ``perturbation_shift`` and turned about the approach axis by up to ``perturbation_angle``."""
    from useek.geometry.transforms import axis_angle_to_matrix

    out = [("nominal", pick), ("half turn", pick @ HALF_TURN_Z)]
    for k in range(settings.grasp_perturbations):
        dy, dz = rng.uniform(-settings.perturbation_shift, settings.perturbation_shift, size=2)
        angle = rng.uniform(-settings.perturbation_angle, settings.perturbation_angle)
        base = out[k % 2][1]
        out.append((f"perturbed {k + 1}", base @ make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), angle), [0.0, dy, dz])))
    return out


def choose_grasp(
    panda, scene, demos, obj, cloud: np.ndarray, target_cloud: np.ndarray, target_truth, intended: dict[str, np.ndarray], result, rng, centre: bool = False
) -> ChosenGrasp | None:
    """Transfer every demo; try each one's nominal grasp and half-turn twin, then their
    perturbations, then (for a rule with ``roll_candidates``) the same candidates of the frame's
    half turn about its primary axis; the first candidate that IK reaches (pre-grasp free of the table and the
    object), with a straight, continuous approach and a planned path to the pre-grasp, is used.
    None, with ``result.failure`` set, when there is none. ``intended``: the instance's
    ground-truth grasp per demo name, against which ``result.pick_offset_*`` is measured.
    ``centre`` (with ``ExecutionSettings.centre_grasps``): re-centre each transferred grasp
    between the fingers as the demo's was."""
    from useek.sim.panda import IKError
    from useek.sim.planner import PlanningError

    s = panda.settings
    reasons: list[str] = []
    staged: list[list[tuple]] = [[], [], []]
    for demo in demos:
        try:
            frame, seconds = demo.method.frame(cloud, obj.world_keypoints(scene.client))
            target_frame, seconds2 = target_frame_of(demo.method, target_cloud, target_truth)
            grasp_pose, seconds3 = demo.method.pick(cloud, frame)
        except ValueError as exc:
            reasons.append(f"{demo.name}: no frame ({exc})")
            continue
        result.inference_s = max(result.inference_s, seconds + seconds2 + seconds3)
        centring = centre and s.centre_grasps
        if centring:
            from useek.manipulation.refinement import recentred_grasp

            grasp_pose, shift = recentred_grasp(grasp_pose, cloud, demo.closing_offset)
            result.centring_shift_m = shift
        offset = grasp_offset(grasp_pose, intended[demo.name])
        if result.pick_offset_rad is None or offset[1] < result.pick_offset_rad:
            result.pick_offset_m, result.pick_offset_rad = offset
            result.pick_offset_local = local_offset(grasp_pose, intended[demo.name])
        twin = copy.deepcopy(rng)  # the turned frame's candidates get the same perturbations, and leave the stream as it was
        for i, (label, pick) in enumerate(grasp_candidates(grasp_pose, s, rng)):
            staged[0 if i < 2 else 1].append((demo, label, pick, frame, target_frame))
        roll = getattr(demo.method, "roll_axis", None)
        if roll is not None:  # the frame's half turn about its axis: its grasp after every candidate of the frame's own
            from useek.manipulation.frames import half_turn

            turned = frame @ half_turn(roll)
            turned_pick, _ = demo.method.pick(cloud, turned)
            if centring:
                turned_pick = recentred_grasp(turned_pick, cloud, demo.closing_offset)[0]
            for label, pick in grasp_candidates(turned_pick, s, twin):
                staged[2].append((demo, f"turned frame, {label}", pick, turned, target_frame))
    free_of_both = panda.collision_checker([scene.table, obj.body])
    free_approach = panda.collision_checker([scene.table], touching=[obj.body])
    for demo, label, pick, frame, target_frame in staged[0] + staged[1] + staged[2]:
        try:
            q_pre = panda.inverse(approach_pose(pick, s.approach_distance), is_free=free_of_both, near=panda.joints())
            descent = panda.cartesian_path(q_pre, pick, is_free=free_approach)
        except IKError:
            reasons.append(f"{demo.name} {label}: ik")
            continue
        try:
            plan = panda.plan(q_pre, [scene.table, obj.body])
        except PlanningError:
            reasons.append(f"{demo.name} {label}: planning")
            continue
        result.planning_s += plan.seconds
        return ChosenGrasp(demo.name, label, pick, frame, target_frame, demo, q_pre, plan.path, descent)
    kind = "ik" if reasons and all(r.endswith("ik") for r in reasons) else ("planning" if any(r.endswith("planning") for r in reasons) else "no frame")
    result.failure = f"{kind} ({'; '.join(reasons[:4])})"
    return None


def grasp_and_lift(panda, scene, obj, grasp: ChosenGrasp, lift: float, success_lift: float, recorder, result) -> Lifted | None:
    """Approach (planned, then straight in), close, release the support, lift straight up by
    ``lift``: a grasp success when the object rose at least ``success_lift`` with a finger still
    on it. The lifted state, or None (failure set)."""
    from useek.sim.panda import IKError

    recorder.phase(f"approaching the {grasp.demo} grasp")
    panda.follow(grasp.approach, 0.04)
    panda.follow(grasp.descent, 0.04, settle_steps=30)
    recorder.phase("closing the fingers, lifting")
    panda.set_fingers(0.0)
    in_hand = panda.hand_T_body(obj.body)
    body_at_grasp = obj.pose(scene.client)
    scene.release(obj)
    z0 = body_at_grasp[2, 3]
    lifted_pose = make_transform(grasp.pick[:3, :3], grasp.pick[:3, 3] + [0, 0, lift])
    try:
        path = panda.cartesian_path(panda.joints(), lifted_pose, is_free=panda.collision_checker([scene.table]))
    except IKError:
        result.failure = "ik (lift)"
        return None
    panda.follow(path, 0.0, holding=True)
    lifted = obj.pose(scene.client)[2, 3] - z0
    result.slip_lift_m, result.slip_lift_rad = pose_error(panda.hand_T_body(obj.body), in_hand)
    recorder.snap(scene, f"grasped and lifted {lifted:.2f} m")
    result.grasp_success = bool(lifted >= success_lift and panda.finger_contacts(obj.body) >= 1)
    if not result.grasp_success:
        result.failure = f"grasp (lifted {lifted:.3f} m)"
        return None
    return Lifted(path[-1], in_hand, body_at_grasp)


__all__ = ["ChosenGrasp", "Lifted", "choose_grasp", "grasp_and_lift", "grasp_candidates", "local_offset"]
