"""StructFormer from Python: which objects an instruction names, and where each one goes.

The same deterministic runtime as the firmware (`structformer-runtime`, in Rust), on numpy
point clouds: one `(n, 3)` array of points per segmented object (table frame, metres: x away
from the robot, y to its left, z up from the table) and one `(n, 3)` array of colours in
[0, 1] (or 0-255 integers). The same inputs give the same bits on every run and machine.

    import structformer as sf
    model = sf.Model("models/default.sfw")
    plan = model.plan(points, colours, "put the blue objects in a line on the left")
    plan.selection          # the objects to move, in placing order
    plan.poses.rotation[k], plan.poses.translation[k]   # object plan.selection[k]: p' = R p + t

Instructions are English (read by the runtime's parser, as `firmware-sim parse`), structured
keywords (`shape="circle", size="large", select="color:blue"`, as `firmware-sim plan`'s
flags), or the model's tokens (9 token strings or ids). Errors: `structformer.errors`.
"""

from dataclasses import dataclass, field
import os
from typing import List, Optional, Sequence

import numpy as np

from . import _native
from .ply import read_ply, read_scene
from .errors import (
    InstructionError,
    LoadError,
    RunError,
    StructFormerError,
    TokenizerError,
)

__all__ = [
    "Model",
    "Instruction",
    "Selection",
    "Poses",
    "Plan",
    "parse",
    "resample",
    "read_ply",
    "read_scene",
    "StructFormerError",
    "LoadError",
    "RunError",
    "TokenizerError",
    "InstructionError",
    "MAX_OBJECTS",
]

__version__ = _native.VERSION

#: Most objects one call takes (the selection network's maximum on the shipped model is 11).
MAX_OBJECTS = _native.MAX_OBJECTS

# Words of the structured instruction, in bin order (the vocabulary's `radius:0..2`, ...).
SIZE_WORDS = ("small", "medium", "large")
X_WORDS = ("bottom", "middle", "top")
Y_WORDS = ("right", "center", "left")
FACING_WORDS = ("south", "east", "north", "west")
_SHAPES = {
    "circle": "circle", "ring": "circle",
    "line": "line", "row": "line",
    "tower": "tower", "stack": "tower",
    "dinner": "dinner", "table-setting": "dinner", "table_setting": "dinner",
}


def parse(text: str) -> dict:
    """The fields an English instruction gives, as vocabulary tokens (None where it does not say):
    `shape`, `radius`, `position_x`, `position_y`, `rotation`, `query` and `anchor`
    (`class`, `color`, `material`). Raises `InstructionError` with the parser's message."""
    return _native.parse(text)


def resample(points, colours=None, num_pts: int = 512, seed: int = 0, index: int = 0):
    """Object `index`'s cloud with exactly `num_pts` points, chosen as `firmware-sim plan`
    chooses them (a seeded random subset, or draws with replacement when there are fewer):
    `(points, colours)`, colours None when not given."""
    xyz = _points(points, "points", index)
    ids = np.asarray(_native.resample_indices(len(xyz), int(num_pts), int(seed), int(index)), dtype=np.int64)
    rgb = None if colours is None else _colours(colours, len(xyz), index)
    return xyz[ids], (None if rgb is None else rgb[ids])


@dataclass
class Instruction:
    """The 9-token selection sentence (`tokens`, their `ids` in the model's vocabulary) and the
    defaults applied to what the instruction left unsaid. The first 5 tokens are the
    structure sentence the pose generator reads."""

    tokens: List[str]
    ids: List[int]
    defaults_applied: List[str] = field(default_factory=list)


@dataclass
class Selection:
    """Per object, in input order: the selection network's `logits` and `selected` (logit > 0)."""

    logits: np.ndarray
    selected: np.ndarray


@dataclass
class Poses:
    """One prediction of the pose generator for k query objects (decoding order).

    `structure`: the structure frame in the table frame, `[x, y, z, R row by row]` (12);
    `objects`: each object's pose in the structure frame (k x 12); `rotation` (k x 3 x 3) and
    `translation` (k x 3): the rigid motion of each object's points in the table frame,
    `p' = R p + t`; `centroids` (k x 3): the centroid the model used; `pick_from`, `place_at`
    (k x 3) and `yaw` (k): the top-down pick-and-place the simulator's arm makes of it
    (centroid from, to, turn about the vertical in radians; tilts dropped)."""

    structure: np.ndarray
    objects: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    centroids: np.ndarray
    pick_from: np.ndarray
    place_at: np.ndarray
    yaw: np.ndarray


@dataclass
class Plan:
    """The whole pipeline's answer: the instruction as tokens, the selection, and the poses of
    the selected objects. `selection[k]` is the input index of the object `poses` row k
    belongs to (the placing order). `points` holds each object's point count as given (the
    model saw `num_pts` of them)."""

    instruction: Instruction
    num_pts: int
    points: List[int]
    colour: List[bool]
    logits: np.ndarray
    selected: np.ndarray
    selection: np.ndarray
    poses: Poses

    def to_json(self, files: Optional[Sequence[str]] = None) -> dict:
        """The document `firmware-sim plan` prints for the same scene (docs/plan.md), as a
        dict; `files` names the objects (their PLY paths) where the command has them."""
        name = (lambda i: {"file": str(files[i])}) if files is not None else (lambda i: {})
        p = self.poses
        objects = [
            {"index": i, **name(i), "points": int(self.points[i]), "colour": bool(self.colour[i]),
             "logit": float(self.logits[i]), "selected": bool(self.selected[i])}
            for i in range(len(self.logits))
        ]
        moves = [
            {"order": k, "object": int(q), **name(int(q)), "centroid": p.centroids[k].tolist(),
             "pose_in_structure": p.objects[k].tolist(),
             "world_motion": {"rotation": p.rotation[k].tolist(), "translation": p.translation[k].tolist()},
             "top_down": {"from": p.pick_from[k].tolist(), "to": p.place_at[k].tolist(), "yaw_rad": float(p.yaw[k])}}
            for k, q in enumerate(self.selection)
        ]
        return {
            "instruction": {"tokens": list(self.instruction.tokens), "defaults_applied": list(self.instruction.defaults_applied)},
            "num_pts": self.num_pts,
            "objects": objects,
            "selection": [int(q) for q in self.selection],
            "structure_pose": p.structure.tolist(),
            "poses": moves,
        }


class Model:
    """A `.sfw` model file, loaded and checked once, with the arena every call works in.

    `Model(path)` or `Model(bytes)`; raises `LoadError` for a file the runtime cannot use.
    The object owns its arena (`arena_bytes`), so calls on one `Model` run one at a time;
    use one `Model` per thread to run in parallel (the interpreter lock is released while
    the networks run)."""

    def __init__(self, source):
        if isinstance(source, (bytes, bytearray, memoryview)):
            data = bytes(source)
        else:
            with open(os.fspath(source), "rb") as f:
                data = f.read()
        self._m = _native.NativeModel(data)
        self.vocabulary: List[str] = self._m.vocabulary()
        self._ids = {t: i for i, t in enumerate(self.vocabulary)}

    @property
    def arena_bytes(self) -> int:
        """Bytes of working memory this object holds for its calls."""
        return self._m.arena_bytes

    @property
    def selection_config(self) -> Optional[dict]:
        """The selection network's configuration (`num_pts`, `max_objects`, `use_rgb`, ...), or None."""
        return self._m.selection_config

    @property
    def pose_config(self) -> Optional[dict]:
        """The pose network's configuration (`num_pts`, `max_objects`, `max_other_objects`, ...), or None."""
        return self._m.pose_config

    @property
    def num_pts(self) -> int:
        """Points per object the networks take."""
        c = self.selection_config or self.pose_config
        return c["num_pts"]

    # ---- instructions -------------------------------------------------------------------

    def instruction(self, text: Optional[str] = None, **fields) -> Instruction:
        """An English instruction or the structured keywords (`shape`, `size`, `x`, `y`,
        `facing`, `select`, `anchor`; as `firmware-sim plan`'s flags and with its defaults)
        as the 9-token sentence. Raises `InstructionError` naming the word and its choices."""
        if text is not None and fields:
            raise InstructionError("give the instruction in English or as keywords, not both")
        if text is not None:
            fields = _fields_of_english(text)
        tokens, defaults = self._tokens(**fields)
        return Instruction(tokens=tokens, ids=self._token_ids(tokens), defaults_applied=defaults)

    def _sentence(self, instruction, fields, n: int) -> List[int]:
        """Token ids of length `n` (9: selection, 5: structure) from any instruction form."""
        if instruction is None or isinstance(instruction, str):
            if instruction is None and not fields:
                raise InstructionError("no instruction: give English text, keywords (shape=..., select=...) or tokens")
            return self.instruction(instruction, **fields).ids[:n]
        if fields:
            raise InstructionError("give the instruction one way: English, keywords or tokens")
        if isinstance(instruction, Instruction):
            return list(instruction.ids[:n])
        items = list(instruction.tolist() if isinstance(instruction, np.ndarray) else instruction)
        if len(items) not in (n, 9):
            raise InstructionError(f"{len(items)} tokens: the sentence has {n} (or the 9 of a selection sentence)")
        if all(isinstance(t, str) for t in items):
            ids = self._token_ids(items)
        elif all(isinstance(t, (int, np.integer)) and not isinstance(t, bool) for t in items):
            ids = [int(t) for t in items]
            if any(i < 0 or i > 0xFFFFFFFF for i in ids):
                raise InstructionError("token ids are non-negative 32-bit integers")
        else:
            raise InstructionError("tokens are all strings (`color:blue`, `PAD`) or all integer ids")
        return ids[:n]

    def _token_ids(self, tokens: Sequence[str]) -> List[int]:
        ids = []
        for t in tokens:
            if t not in self._ids:
                raise InstructionError(f"the model's vocabulary has no token {t}")
            ids.append(self._ids[t])
        return ids

    def _choices(self, ty: str) -> str:
        values = [t.split(":", 1)[1] for t in self.vocabulary if t.startswith(ty + ":") and not t.endswith(":MASK")]
        return f" (one of {', '.join(values)})" if values else ""

    def _tokens(self, shape=None, size=None, x=None, y=None, facing=None, select=None, anchor=()):
        """The structured words as the 9 tokens, with `firmware-sim plan`'s defaults and checks."""
        defaults: List[str] = []

        def word_bin(name, given, words, default):
            w = default if given is None else str(given).lower()
            if w not in words:
                raise InstructionError(f"{name}={w!r}: expected one of {', '.join(words)}")
            if given is None:
                defaults.append(f"{name} {default} (not given)")
            return words.index(w)

        if shape is None:
            raise InstructionError("no structure: shape= circle, line, tower or dinner (the table setting)")
        s = _SHAPES.get(str(shape).lower())
        if s is None:
            raise InstructionError(f"shape={shape!r}: expected circle, line, tower or dinner (the table setting)")
        if s in ("circle", "line"):
            radius = f"radius:{word_bin('size', size, SIZE_WORDS, 'medium')}"
        elif size is not None:
            raise InstructionError(f"size={size!r}: a {s} has no size (only circles and lines do)")
        else:
            radius = "PAD"
        xb = word_bin("x", x, X_WORDS, "middle")
        yb = word_bin("y", y, Y_WORDS, "center")
        rot = word_bin("facing", facing, FACING_WORDS, "north")
        if select is None:
            raise InstructionError("no objects named: select= color:blue, class:Mug, same:color, height:greater, ...")
        if ":" not in select:
            raise InstructionError(f"select={select!r}: expected TYPE:VALUE, e.g. color:blue, class:Mug, same:color, height:greater")
        ty, value = select.split(":", 1)
        ty = "volumn" if ty == "volume" else ty  # the vocabulary's spelling
        if ty in ("color", "material", "class"):
            query, needs_anchor = f"{ty}:{value}", False
        elif ty == "same" and value in ("color", "material", "class"):
            query, needs_anchor = f"{value}:MASK", True
        elif ty == "same":
            raise InstructionError(f"select={select!r}: expected same:color, same:material or same:class")
        elif ty in ("height", "volumn") and value in ("less", "greater", "equal"):
            query, needs_anchor = f"{ty}:{value}", True
        elif ty in ("height", "volumn"):
            raise InstructionError(f"select={select!r}: expected less, greater or equal")
        else:
            raise InstructionError(f"select={select!r}: unknown type {ty!r} (color, material, class, same, height, volume)")
        if query not in self._ids or (query.endswith(":MASK") and not needs_anchor):
            raise InstructionError(f"select={select!r}: {value!r} is not in the vocabulary{self._choices(ty)}")
        anchor = [anchor] if isinstance(anchor, str) else list(anchor or ())
        slots = ["PAD", "PAD", "PAD"]
        kinds = ["class", "color", "material"]
        if needs_anchor:
            if not anchor:
                raise InstructionError(f"select={select!r} needs an anchor (e.g. anchor=['class:Mug', 'color:red'])")
            slots = [f"{k}:MASK" for k in kinds]
            for a in anchor:
                if ":" not in a:
                    raise InstructionError(f"anchor {a!r}: expected TYPE:VALUE")
                aty, aval = a.split(":", 1)
                if aty not in kinds:
                    raise InstructionError(f"anchor {a!r}: the anchor is described by class, color and material")
                if a not in self._ids or aval == "MASK":
                    raise InstructionError(f"anchor {a!r}: {aval!r} is not in the vocabulary{self._choices(aty)}")
                slots[kinds.index(aty)] = a
        elif anchor:
            raise InstructionError(f"anchor: select={select!r} names the objects directly; an anchor belongs to same: and comparisons")
        tokens = [f"shape:{s}", f"rotation:{rot}", f"position_x:{xb}", f"position_y:{yb}", radius, query, *slots]
        return tokens, defaults

    # ---- the networks -------------------------------------------------------------------

    def select(self, points, colours=None, instruction=None, **fields) -> Selection:
        """Which of the objects the instruction refers to. `points`: one `(num_pts, 3)` array
        per object; `colours` likewise (the shipped model needs them). Raises `RunError`."""
        objs = _objects(points, colours)
        logits, selected = self._m.select(objs, self._sentence(instruction, fields, 9))
        return Selection(logits=np.asarray(logits, dtype=np.float32), selected=np.asarray(selected, dtype=bool))

    def poses(self, query_points, other_points=(), instruction=None, query_colours=None, other_colours=None,
              seed: Optional[int] = None, samples: int = 1, **fields):
        """Goal poses for the `query` objects (placing order) with the `other` objects as
        context: one `Poses` with dropout off (`seed` None), else a list of `samples` dropout
        samples from `seed` (sample b is the same bits whatever the count)."""
        q = _objects(query_points, query_colours)
        o = _objects(other_points, other_colours, first=len(q))
        sentence = self._sentence(instruction, fields, 5)
        if seed is None:
            return _poses(self._m.poses(q, o, sentence)[0])
        return [_poses(d) for d in self._m.poses(q, o, sentence, int(seed), int(samples))]

    def plan(self, points, colours=None, instruction=None, seed: int = 0, **fields) -> Plan:
        """The whole pipeline, as `firmware-sim plan`: the instruction (English, keywords or
        tokens) to its sentence with defaults, every cloud resampled to `num_pts` points (a
        fixed stream from `seed`; a cloud of exactly `num_pts` points is kept as given),
        selection, then the poses of the selected objects in input order with the rest as
        context, dropout off."""
        if isinstance(instruction, str) or instruction is None:
            ins = self.instruction(instruction, **fields)
        elif isinstance(instruction, Instruction):
            ins = instruction
        else:
            ids = self._sentence(instruction, fields, 9)
            ins = Instruction(tokens=[self.vocabulary[i] if i < len(self.vocabulary) else str(i) for i in ids], ids=ids)
        pts = _as_list(points, "points")
        cols = [None] * len(pts) if colours is None else _as_list(colours, "colours")
        if len(cols) != len(pts):
            raise ValueError(f"{len(pts)} point arrays but {len(cols)} colour arrays")
        counts = [len(_points(p, "points", i)) for i, p in enumerate(pts)]
        sampled = [resample(p, c, self.num_pts, seed, i) for i, (p, c) in enumerate(zip(pts, cols))]
        logits, selected, query, pose = self._m.rearrange(_objects([s[0] for s in sampled], [s[1] for s in sampled]), ins.ids)
        return Plan(
            instruction=ins,
            num_pts=self.num_pts,
            points=counts,
            colour=[c is not None for c in cols],
            logits=np.asarray(logits, dtype=np.float32),
            selected=np.asarray(selected, dtype=bool),
            selection=np.asarray(query, dtype=np.int64),
            poses=_poses(pose),
        )


# ---- conversions ----------------------------------------------------------------------------

def _fields_of_english(text: str) -> dict:
    """The structured keywords an English sentence gives (what it leaves unsaid is left out,
    so the keywords' defaults apply and are reported)."""
    p = _native.parse(text)
    if p["shape"] is None:
        raise InstructionError("the sentence names no structure (circle, line, tower or table setting)")
    if p["query"] is None:
        raise InstructionError("the sentence does not say which objects to move")
    ty, value = p["query"].split(":", 1)
    fields = {"shape": p["shape"].split(":", 1)[1], "select": f"same:{ty}" if value == "MASK" else p["query"]}
    for key, token, words in (("size", "radius", SIZE_WORDS), ("x", "position_x", X_WORDS),
                              ("y", "position_y", Y_WORDS), ("facing", "rotation", FACING_WORDS)):
        if p[token] is not None:
            fields[key] = words[int(p[token].split(":", 1)[1])]
    anchor = [p["anchor"][k] for k in ("class", "color", "material") if p["anchor"][k] is not None]
    if anchor:
        fields["anchor"] = anchor
    return fields


def _as_list(objs, what: str) -> list:
    if isinstance(objs, np.ndarray):
        if objs.ndim == 2:
            raise ValueError(f"{what}: one (n, 3) array per object; for a single object pass [array]")
        return list(objs)
    return list(objs)


def _points(p, what: str, index: int) -> np.ndarray:
    a = np.asarray(p)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"object {index}: {what} must be an (n, 3) array, got shape {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float32)


def _colours(c, n: int, index: int) -> np.ndarray:
    a = np.asarray(c)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"object {index}: colours must be an (n, 3) array, got shape {a.shape}")
    if a.shape[0] != n:
        raise ValueError(f"object {index}: {a.shape[0]} colours for {n} points")
    if np.issubdtype(a.dtype, np.integer):
        # 0-255 integers, as PLY files store them (the simulator's reader divides the same way)
        return np.ascontiguousarray(np.clip(a.astype(np.float64) / 255.0, 0.0, 1.0), dtype=np.float32)
    return np.ascontiguousarray(a, dtype=np.float32)


def _objects(points, colours, first: int = 0):
    """`[(xyz bytes, rgb bytes or None)]` for the native calls."""
    pts = _as_list(points, "points")
    cols = [None] * len(pts) if colours is None else _as_list(colours, "colours")
    if len(cols) != len(pts):
        raise ValueError(f"{len(pts)} point arrays but {len(cols)} colour arrays")
    out = []
    for i, (p, c) in enumerate(zip(pts, cols)):
        xyz = _points(p, "points", first + i)
        rgb = None if c is None else _colours(c, len(xyz), first + i)
        out.append((xyz.tobytes(), None if rgb is None else rgb.tobytes()))
    return out


def _poses(d: dict) -> Poses:
    k = len(d["objects"])
    f32 = lambda v, shape: np.asarray(v, dtype=np.float32).reshape(shape)
    return Poses(
        structure=f32(d["structure"], (12,)),
        objects=f32(d["objects"], (k, 12)),
        rotation=f32(d["rotation"], (k, 3, 3)),
        translation=f32(d["translation"], (k, 3)),
        centroids=f32(d["centroids"], (k, 3)),
        pick_from=f32([m[0] for m in d["top_down"]], (k, 3)),
        place_at=f32([m[1] for m in d["top_down"]], (k, 3)),
        yaw=f32([m[2] for m in d["top_down"]], (k,)),
    )
