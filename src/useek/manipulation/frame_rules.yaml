# Task-frame rules per category (see useek.manipulation.frames).
#
# Keypoints are named by their KeypointNet semantic ids (useek.data.categories). Each rule gives
#   primary:   the exact axis of the frame;
#   secondary: a direction orthogonalised against the primary axis (the third axis completes a
#              right-handed frame);
#   fallback:  (optional) the secondary rule used when the declared one is degenerate;
#   origin:    keypoint (one id), mean (several ids), or grasp_on_axis: the demo grasp position
#              projected on the primary axis, stored as a fraction of the from -> to segment;
#   tolerance: keypoints closer than this fraction of the object size, or directions whose sine
#              with the primary axis is below it, are degenerate.
# Axis kinds: keypoints (from the mean of `from` to the mean of `to`); flat_side (for flat parts:
# the primary axis crossed with the smallest-variance direction of the cloud points within
# `radius` x object size of the segment between the `near` ids, i.e. the in-plane direction
# across the part, signed toward the mean of `sign_toward`, or away from the side where the part's
# mass hangs: the centroid of the cloud points beyond the mean of `sign_away_beyond` along the
# primary axis, measured from the primary axis line; or away from the side of the primary axis
# line where the `sign_away_from` keypoints lie).
# Options: half_turn_check (the frame or its half turn about the primary axis, whichever puts the
# cloud nearer the demo cloud; useek.manipulation.frames.nearer_demo_turn) and roll_candidates
# (a robot executing the frame's grasp also tries the grasp of the frame's half turn about the
# primary axis, after the frame's own: the roll's sign is the rule's weak cue).

airplane:
  # x along the wingtips (left -> right), z along nose -> tail, origin = grasp projected on z
  primary: {axis: z, kind: keypoints, from: [0], to: [2]}
  secondary: {axis: x, kind: keypoints, from: [3], to: [5]}
  origin: {kind: grasp_on_axis}
  tolerance: 0.05

guitar:
  # y from the body's bottom (the mean of its bottom corners) to the head, x across the body
  # (bottom corners). The neck-body joint (id 1) is the detector's least accurate channel (6.7 %
  # of the span, median): an axis from it to the head was off by 0.104 rad (median) on complete
  # test clouds with the shipped student, this longer one by 0.053 rad.
  primary: {axis: y, kind: keypoints, from: [4, 5], to: [0]}
  secondary: {axis: x, kind: keypoints, from: [5], to: [4]}
  origin: {kind: grasp_on_axis}
  tolerance: 0.05

knife:
  # y along the blade/handle line (handle end -> tip); the keypoints are nearly collinear, so the
  # roll comes from the blade: the direction across it (edge -> spine) is the axis crossed with
  # the blade's smallest-variance direction (its flat normal, from the points near the tip ->
  # heel segment), signed away from the heel (id 3, the edge end of the blade at the handle):
  # right on 198 of 200 procedural test knives with annotated keypoints and 162 of 200 with the
  # shipped student's. The blade's mass below the handle's line (the earlier cue) was right on
  # 153 and 162: a narrow blade on a high spine hangs above the line.
  # The heel sits a few millimetres to a centimetre or two off the axis, so a keypoint error of
  # that size flips the roll (the shipped student's keypoints are 1-4 cm off on camera clouds):
  # the grasp of the frame's half turn about the axis is tried when the frame's own is not
  # executable (a lying knife's flipped grasp comes from under the table). On 40 feasible knife
  # episodes this took USEEK from 0.375 to 0.60 overall (IK failures 14 -> 1) and left the oracle
  # at 0.90 (docs/results/manipulation/knife_roll, code eb1604d).
  primary: {axis: y, kind: keypoints, from: [1], to: [0]}
  secondary: {axis: z, kind: flat_side, near: [0, 3], radius: 0.08, sign_away_from: [3]}
  origin: {kind: grasp_on_axis}
  tolerance: 0.02
  roll_candidates: true

mug:
  # y along the body axis (bottom -> rim), z from the handle toward the body (handle at -z)
  primary: {axis: y, kind: keypoints, from: [4, 6], to: [0, 2]}
  secondary: {axis: z, kind: keypoints, from: [8, 10], to: [0, 2, 4, 6]}
  origin: {kind: mean, ids: [0, 2, 4, 6]}
  tolerance: 0.05
