# Manipulation tasks per category (see useek.sim.tasks.TaskSpec for every field and its default).
#
# Poses are world_T_object; world z is up; object frames are the canonical ShapeNet frames (y up).
# Rotations are named (upright, lying, chopping; see useek.sim.tasks.NAMED_ROTATIONS) or given as
# 3x3 row-major lists. A grasp puts the gripper centre at `fraction` of the way from the mean of
# keypoints `start` to the mean of `end` (plus `offset`, canonical metres), moving along canonical
# `approach`, the fingers closing along canonical `close_axis`. `centre_grasps: true` re-centres
# transferred grasps between the fingers as the demo's was (useek.manipulation.refinement; not for
# the knife: the fingers' slab by its handle also sees the blade). A user file in this format adds
# or overrides tasks: `useek sim evaluate --tasks FILE`, or useek.sim.tasks.register_tasks(FILE).

airplane:
  # the paper's two demos: a grasp on the fuselage ahead of the wings and one behind them, from
  # above; any initial pose (held by a support), placed upright at a target
  grasps:
    - {name: front, start: [0], end: [2], fraction: 0.15}
    - {name: rear, start: [0], end: [2], fraction: 0.72}
  centre_grasps: true

guitar:
  # from one stand to another (upright, any heading), held by the neck from the front (the neck
  # sits on the front face of the body: the grasp centre is 12 mm in front of the joint-head line)
  grasps:
    - {name: neck, start: [1], end: [0], fraction: 0.45, approach: [0.0, 0.0, 1.0], offset: [0.0, 0.0, 0.012]}
  centre_grasps: true  # a grasp 1.5 cm off the neck's centre is caught by a fingertip and slips out
  initial: yaw
  initial_clearance: [0.05, 0.08]
  target_low: [0.35, -0.35, 0.12]
  target_high: [0.5, -0.2, 0.16]

knife:
  # picked from the table by the handle, from above; placed blade-down to chop
  grasps:
    - {name: handle, start: [1], end: [0], fraction: 0.22, approach: [-1.0, 0.0, 0.0], close_axis: [0.0, 0.0, 1.0]}
  demo_rotation: lying
  initial: yaw
  initial_base: lying
  initial_clearance: [0.01, 0.02]
  target_base: chopping
  target_low: [0.4, -0.3, 0.12]
  target_high: [0.55, -0.15, 0.18]

mug:
  # (beyond the paper) the body grasped across its diameter from the side opposite the handle,
  # from poses tilted up to 45 degrees; placed upright (a pinch at the rim let the mug swing about
  # the fingers in 8 of 8 oracle trials)
  grasps:
    - {name: body, start: [4, 6], end: [0, 2], fraction: 0.5, approach: [0.0, 0.0, -1.0]}
  centre_grasps: true
  initial: tilted
  target_low: [0.4, -0.3, 0.06]
  target_high: [0.55, -0.15, 0.1]
