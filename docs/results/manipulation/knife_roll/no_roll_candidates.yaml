# The knife's frame rule as shipped, with one option changed (see README.md here).
knife:
  primary:
    axis: y
    kind: keypoints
    from:
    - 1
    to:
    - 0
  secondary:
    axis: z
    kind: flat_side
    near:
    - 0
    - 3
    radius: 0.08
    sign_away_from:
    - 3
  origin:
    kind: grasp_on_axis
  tolerance: 0.02
