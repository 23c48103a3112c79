"""Task frames from keypoints: the declared per-category rules of ``frame_rules.yaml``.

A frame is a 4x4 ``world_T_frame``. Its rotation columns are the x, y, z axes: the rule's primary
axis exactly, its secondary direction orthogonalised against it, and the third axis completing a
right-handed frame. Every step is equivariant: move the keypoints and the cloud by T and the frame
becomes ``T @ frame``. Pure numpy, no simulator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from useek.geometry.transforms import make_transform
from useek.geometry.validation import as_cloud

RULES_FILE = Path(__file__).with_name("frame_rules.yaml")
AXES = {"x": 0, "y": 1, "z": 2}
AXIS_KINDS = ("keypoints", "flat_side")
ORIGIN_KINDS = ("keypoint", "mean", "grasp_on_axis")

#: Semantic id -> keypoint position (3,), in any frame.
SemanticKeypoints = Mapping[int, np.ndarray]


class FrameError(ValueError):
    """Keypoints or points from which the declared frame cannot be built (coincident or
    collinear keypoints, missing ids, too few points near a part)."""


@dataclass(frozen=True)
class AxisRule:
    """One axis of a rule (see ``frame_rules.yaml`` for the kinds)."""

    axis: str
    kind: str = "keypoints"
    start: tuple[int, ...] = ()
    end: tuple[int, ...] = ()
    near: tuple[int, ...] = ()
    radius: float = 0.08
    sign_toward: tuple[int, ...] = ()
    sign_away_beyond: tuple[int, ...] = ()
    sign_away_from: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.axis not in AXES:
            raise ValueError(f"axis must be x, y or z, got {self.axis!r}")
        if self.kind not in AXIS_KINDS:
            raise ValueError(f"axis kind must be one of {AXIS_KINDS}, got {self.kind!r}")
        if self.kind == "keypoints" and not (self.start and self.end):
            raise ValueError("a keypoints axis needs 'from' and 'to' ids")
        cues = sum(bool(c) for c in (self.sign_toward, self.sign_away_beyond, self.sign_away_from))
        if self.kind == "flat_side" and not (len(self.near) == 2 and cues == 1 and self.radius > 0):
            raise ValueError("a flat_side axis needs two 'near' ids, a positive radius and one sign cue: 'sign_toward', 'sign_away_beyond' or 'sign_away_from' ids")

    @property
    def ids(self) -> set[int]:
        return set(self.start) | set(self.end) | set(self.near) | set(self.sign_toward) | set(self.sign_away_beyond) | set(self.sign_away_from)


@dataclass(frozen=True)
class OriginRule:
    """Where the frame's origin is: a keypoint, a mean of keypoints, or the demo grasp projected
    on the primary axis (stored as a fraction of its from -> to segment by :func:`fit_origin`)."""

    kind: str
    ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in ORIGIN_KINDS:
            raise ValueError(f"origin kind must be one of {ORIGIN_KINDS}, got {self.kind!r}")
        if self.kind == "keypoint" and len(self.ids) != 1:
            raise ValueError("a keypoint origin needs exactly one id")
        if self.kind == "mean" and not self.ids:
            raise ValueError("a mean origin needs ids")


@dataclass(frozen=True)
class FrameRule:
    """The frame rule of one category."""

    category: str
    primary: AxisRule
    secondary: AxisRule
    origin: OriginRule
    tolerance: float = 0.05
    fallback: AxisRule | None = None
    half_turn_check: bool = False
    roll_candidates: bool = False

    def __post_init__(self) -> None:
        if self.primary.kind != "keypoints":
            raise ValueError("the primary axis must be of kind keypoints")
        if self.primary.axis == self.secondary.axis or (self.fallback is not None and self.fallback.axis == self.primary.axis):
            raise ValueError("the secondary axis must differ from the primary axis")
        if not 0 < self.tolerance < 1:
            raise ValueError(f"tolerance must be in (0, 1), got {self.tolerance}")

    @property
    def required_ids(self) -> list[int]:
        """Every semantic id the rule reads."""
        ids = self.primary.ids | self.secondary.ids | set(self.origin.ids)
        if self.fallback is not None:
            ids |= self.fallback.ids
        return sorted(ids)

    @property
    def needs_points(self) -> bool:
        return "flat_side" in (self.secondary.kind, self.fallback.kind if self.fallback else None)


def _id_list(value: object, key: str) -> tuple[int, ...]:
    """A list of semantic ids (integers; a single integer is one id), or a ValueError naming ``key``."""
    items = [value] if isinstance(value, int) and not isinstance(value, bool) else value
    if not isinstance(items, (list, tuple)) or not all(isinstance(v, int) and not isinstance(v, bool) for v in items):
        raise ValueError(f"{key}: expected a list of semantic ids (integers), got {value!r}")
    return tuple(int(v) for v in items)


def _number(value: object, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise ValueError(f"{key}: expected a finite number, got {value!r}")
    return float(value)


def _mapping(value: object, key: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise ValueError(f"{key}: expected a mapping, got {value!r}")
    return value


def _axis_rule(d: object, key: str = "axis") -> AxisRule:
    d = _mapping(d, key)
    known = {"axis", "kind", "from", "to", "near", "radius", "sign_toward", "sign_away_beyond", "sign_away_from"}
    extra = set(d) - known
    if extra:
        raise ValueError(f"{key}: unknown axis rule keys {sorted(extra, key=str)}")
    return AxisRule(
        axis=str(d.get("axis")),
        kind=str(d.get("kind", "keypoints")),
        start=_id_list(d.get("from", ()), f"{key}.from"),
        end=_id_list(d.get("to", ()), f"{key}.to"),
        near=_id_list(d.get("near", ()), f"{key}.near"),
        radius=_number(d.get("radius", 0.08), f"{key}.radius"),
        sign_toward=_id_list(d.get("sign_toward", ()), f"{key}.sign_toward"),
        sign_away_beyond=_id_list(d.get("sign_away_beyond", ()), f"{key}.sign_away_beyond"),
        sign_away_from=_id_list(d.get("sign_away_from", ()), f"{key}.sign_away_from"),
    )


def _flag(value: object, name: str) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return value


def parse_frame_rules(data: Mapping) -> dict[str, FrameRule]:
    """Rules from the parsed YAML mapping ``category -> rule``.

    Raises:
        ValueError: a malformed rule (the message names the category and the problem).
    """
    rules = {}
    known = {"primary", "secondary", "fallback", "origin", "tolerance", "half_turn_check", "roll_candidates"}
    for category, d in _mapping(data, "frame rules").items():
        try:
            d = _mapping(d, "the rule")
            if set(d) - known:
                raise ValueError(f"unknown keys {sorted(set(d) - known, key=str)}; known: {', '.join(sorted(known))}")
            origin = _mapping(d["origin"], "origin")
            rules[category] = FrameRule(
                category=str(category),
                primary=_axis_rule(d["primary"], "primary"),
                secondary=_axis_rule(d["secondary"], "secondary"),
                origin=OriginRule(str(origin["kind"]), _id_list(origin.get("ids", ()), "origin.ids")),
                tolerance=_number(d.get("tolerance", 0.05), "tolerance"),
                fallback=_axis_rule(d["fallback"], "fallback") if "fallback" in d else None,
                half_turn_check=_flag(d.get("half_turn_check", False), "half_turn_check"),
                roll_candidates=_flag(d.get("roll_candidates", False), "roll_candidates"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"frame rule of {category!r}: {exc}") from exc
    return rules


@lru_cache(maxsize=4)
def load_frame_rules(path: str | None = None) -> dict[str, FrameRule]:
    """The rules of ``path`` (default: the shipped ``frame_rules.yaml``)."""
    from useek.io import read_yaml_mapping

    return parse_frame_rules(read_yaml_mapping(Path(path) if path is not None else RULES_FILE, "categories to rules"))


_USER_RULES: dict[str, FrameRule] = {}


def register_frame_rules(path: str | Path) -> list[str]:
    """Add (or override) the rules of a user's YAML file, in the format of ``frame_rules.yaml``;
    returns the categories it declares.

    Raises:
        FileNotFoundError, ValueError: a missing file, or a malformed rule (named).
    """
    rules = load_frame_rules(str(Path(path).resolve()))
    _USER_RULES.update(rules)
    return sorted(rules)


def frame_rule(category: str) -> FrameRule:
    """The rule of ``category``: a registered user rule, else the shipped one.

    Raises:
        ValueError: no rule for this category (the message lists those with one).
    """
    rules = {**load_frame_rules(), **_USER_RULES}
    if category not in rules:
        raise ValueError(f"no frame rule for category {category!r}; rules exist for {', '.join(sorted(rules))}")
    return rules[category]


def _mean(keypoints: SemanticKeypoints, ids: Sequence[int]) -> np.ndarray:
    missing = [i for i in ids if i not in keypoints]
    if missing:
        raise FrameError(f"keypoints {missing} are missing (have {sorted(keypoints)})")
    values = np.array([np.asarray(keypoints[i], dtype=np.float64).reshape(3) for i in ids])
    if not np.isfinite(values).all():
        raise FrameError(f"keypoints {list(ids)} contain NaN or infinite coordinates")
    return values.mean(axis=0)


def object_size(keypoints: SemanticKeypoints, points: np.ndarray | None = None) -> float:
    """The length scale of tolerances and radii: twice the largest distance of the cloud's points
    (or of the keypoints) from their centroid (rotation-invariant, unlike a bounding box)."""
    P = np.asarray(points if points is not None else list(keypoints.values()), dtype=np.float64).reshape(-1, 3)
    P = P[np.isfinite(P).all(axis=1)]
    if P.shape[0] == 0:
        raise FrameError("no finite keypoints or points to measure the object size")
    size = float(2.0 * np.linalg.norm(P - P.mean(axis=0), axis=1).max())
    if not size > 0.0:
        raise FrameError("all keypoints (and points) coincide: the object has no size")
    return size


def primary_segment(rule: FrameRule, keypoints: SemanticKeypoints, size: float) -> tuple[np.ndarray, np.ndarray]:
    """``(start point, end point)`` of the primary axis.

    Raises:
        FrameError: the two ends coincide within the tolerance.
    """
    a, b = _mean(keypoints, rule.primary.start), _mean(keypoints, rule.primary.end)
    if np.linalg.norm(b - a) < rule.tolerance * size:
        raise FrameError(f"{rule.category}: the primary axis keypoints coincide ({np.linalg.norm(b - a):.3g} apart)")
    return a, b


def _flat_side(
    rule: AxisRule, primary: np.ndarray, keypoints: SemanticKeypoints, points: np.ndarray | None, size: float, origin: np.ndarray | None = None
) -> np.ndarray:
    if points is None:
        raise FrameError("this frame rule needs the cloud's points (flat_side axis)")
    a, b = _mean(keypoints, rule.near[:1]), _mean(keypoints, rule.near[1:])
    ab = b - a
    t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    dist = np.linalg.norm(points - (a + t[:, None] * ab), axis=1)
    near = points[dist <= rule.radius * size]
    if near.shape[0] < 6:
        raise FrameError(f"only {near.shape[0]} points near the part between keypoints {list(rule.near)}")
    centred = near - near.mean(axis=0)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    normal = vecs[:, 0]  # smallest variance: the part's flat normal (sign arbitrary)
    across = np.cross(primary, normal)
    if rule.sign_toward:
        cue = _mean(keypoints, rule.sign_toward) - near.mean(axis=0)
        cue_name = f"keypoints {list(rule.sign_toward)}"
    elif rule.sign_away_from:
        # away from the side of the primary axis line where the sign_away_from keypoints lie
        origin = np.zeros(3) if origin is None else origin
        c = _mean(keypoints, rule.sign_away_from) - origin
        cue = -(c - (c @ primary) * primary)
        cue_name = f"keypoints {list(rule.sign_away_from)}"
    else:
        # away from where the part's mass hangs: the centroid of the points beyond the
        # sign_away_beyond keypoints along the primary axis, measured from the primary axis line
        origin = np.zeros(3) if origin is None else origin
        along = (points - origin) @ primary
        beyond = points[along > (_mean(keypoints, rule.sign_away_beyond) - origin) @ primary]
        if beyond.shape[0] < 6:
            raise FrameError(f"only {beyond.shape[0]} points beyond keypoints {list(rule.sign_away_beyond)}")
        c = beyond.mean(axis=0) - origin
        cue = -(c - (c @ primary) * primary)
        cue_name = f"the points beyond keypoints {list(rule.sign_away_beyond)}"
    side = float(across @ cue)
    if abs(side) < 1e-9 * size:
        raise FrameError(f"{cue_name} give no side of the flat part")
    return across if side > 0 else -across


def _direction(
    rule: AxisRule, primary: np.ndarray, keypoints: SemanticKeypoints, points: np.ndarray | None, size: float, origin: np.ndarray | None = None
) -> np.ndarray:
    if rule.kind == "keypoints":
        return _mean(keypoints, rule.end) - _mean(keypoints, rule.start)
    return _flat_side(rule, primary, keypoints, points, size, origin)


def frame_rotation(rule: FrameRule, keypoints: SemanticKeypoints, points: np.ndarray | None = None) -> np.ndarray:
    """The rotation (3x3, columns x, y, z) of the rule's frame.

    Raises:
        FrameError: degenerate keypoints (and no usable fallback), missing ids or points.
    """
    P = as_cloud(points) if points is not None else None
    size = object_size(keypoints, P)
    a, b = primary_segment(rule, keypoints, size)
    u = (b - a) / np.linalg.norm(b - a)
    problems = []
    for second in (rule.secondary, rule.fallback):
        if second is None:
            continue
        try:
            d = _direction(second, u, keypoints, P, size, a)
        except FrameError as exc:
            problems.append(str(exc))
            continue
        v = d - (d @ u) * u
        if np.linalg.norm(d) < rule.tolerance * size or np.linalg.norm(v) < rule.tolerance * np.linalg.norm(d):
            problems.append(f"the {second.axis} direction is (nearly) parallel to the primary axis or too short")
            continue
        v /= np.linalg.norm(v)
        cols: dict[int, np.ndarray] = {AXES[rule.primary.axis]: u, AXES[second.axis]: v}
        p, s = AXES[rule.primary.axis], AXES[second.axis]
        m = 3 - p - s
        even = (p, s, m) in ((0, 1, 2), (1, 2, 0), (2, 0, 1))
        cols[m] = np.cross(u, v) if even else np.cross(v, u)
        return np.stack([cols[0], cols[1], cols[2]], axis=1)
    raise FrameError(f"{rule.category}: no usable secondary direction: " + "; ".join(problems))


def half_turn(axis: str) -> np.ndarray:
    """The 4x4 half turn about a frame's own ``axis`` (x, y or z)."""
    d = -np.ones(3)
    d[AXES[axis]] = 1.0
    return make_transform(np.diag(d))


def nearer_demo_turn(frame: np.ndarray, points: np.ndarray, demo_frame: np.ndarray, demo_points: np.ndarray, axis: str) -> np.ndarray:
    """``frame`` or its half turn about its own ``axis``: the one under which the cloud, in frame
    coordinates, lies nearer the demo cloud in the demo frame's coordinates (mean distance of
    each point to the nearest demo point). A rule's roll taken from a small offset of one
    keypoint flips with a small error of it; the two hypotheses put the object's parts on
    opposite sides of the axis, and the demo says which side they belong on. Invariant: moving
    the cloud and the frame together changes nothing. (Refining each hypothesis by a few ICP
    steps first decided complete clouds better and camera clouds worse: not kept.)"""
    from useek.geometry.neighbors import nearest_distance

    demo_local = (np.asarray(demo_points, dtype=np.float64) - demo_frame[:3, 3]) @ demo_frame[:3, :3]
    best, best_score = frame, np.inf
    for candidate in (frame, frame @ half_turn(axis)):
        local = (np.asarray(points, dtype=np.float64) - candidate[:3, 3]) @ candidate[:3, :3]
        score = float(nearest_distance(demo_local, local).mean())
        if score < best_score:
            best, best_score = candidate, score
    return best


def fit_origin(rule: FrameRule, keypoints: SemanticKeypoints, grasp_position: np.ndarray) -> float:
    """For a ``grasp_on_axis`` origin: the fraction along the primary from -> to segment of the
    demo grasp position's projection (0 at ``from``, 1 at ``to``)."""
    a, b = primary_segment(rule, keypoints, object_size(keypoints))
    ab = b - a
    return float((np.asarray(grasp_position, dtype=np.float64) - a) @ ab / (ab @ ab))


def task_frame(
    rule: FrameRule, keypoints: SemanticKeypoints, points: np.ndarray | None = None, origin_fraction: float | None = None
) -> np.ndarray:
    """The 4x4 task frame of one object from its semantic keypoints (and cloud, where the rule
    reads it). ``origin_fraction`` is required for ``grasp_on_axis`` origins (see
    :func:`fit_origin`).

    Example: an airplane's frame, z from the nose (id 0) to the tail (id 2), x from the left
    wingtip (id 3) to the right one (id 5), its origin a quarter of the way down the fuselage.
        >>> import numpy as np
        >>> keypoints = {0: np.array([0.0, 0.0, 1.0]), 2: np.array([0.0, 0.0, -1.0]), 3: np.array([-1.0, 0.0, 0.0]), 5: np.array([1.0, 0.0, 0.0])}
        >>> frame = task_frame(frame_rule("airplane"), keypoints, origin_fraction=0.25)
        >>> frame.round(3)
        array([[ 1. ,  0. ,  0. ,  0. ],
               [ 0. , -1. ,  0. ,  0. ],
               [ 0. ,  0. , -1. ,  0.5],
               [ 0. ,  0. ,  0. ,  1. ]])
    """
    R = frame_rotation(rule, keypoints, points)
    if rule.origin.kind == "grasp_on_axis":
        if origin_fraction is None:
            raise ValueError(f"the {rule.category} frame's origin needs the demo's origin_fraction (fit_origin)")
        a, b = primary_segment(rule, keypoints, object_size(keypoints, points))
        origin = a + float(origin_fraction) * (b - a)
    else:
        origin = _mean(keypoints, rule.origin.ids)
    return make_transform(R, origin)


__all__ = [
    "AxisRule",
    "FrameError",
    "FrameRule",
    "OriginRule",
    "fit_origin",
    "frame_rotation",
    "frame_rule",
    "half_turn",
    "load_frame_rules",
    "nearer_demo_turn",
    "parse_frame_rules",
    "register_frame_rules",
    "task_frame",
]
