"""Vocabulary and structured-instruction tokenizer (contract §6).

Token ids follow the original Tokenizer's construction from a `type_vocabs*.json`
file, read in the file's key order.
"""

import json
import math
from collections import OrderedDict

PAD, CLS = "PAD", "CLS"
POSE_TYPES = ("obj_x", "obj_y", "obj_z", "obj_rr", "obj_rp", "obj_ry",
              "struct_x", "struct_y", "struct_z", "struct_rr", "struct_rp", "struct_ry")
STRUCTURE_TYPES = ("shape", "rotation", "position_x", "position_y", "radius")
SELECTION_LENGTH = 9
MAX_ANCHOR_FEATURES = 3


class TokenizeError(ValueError):
    pass


class Tokenizer:
    def __init__(self, type_vocabs, comparator_as_mask=True):
        """type_vocabs: path of a type_vocabs json, or its parsed (ordered) dict.

        comparator_as_mask: the original quirk, a comparator token becomes `type:MASK`
        (needed by original checkpoints); False uses the explicit `type:less` tokens.
        """
        if not isinstance(type_vocabs, dict):
            with open(type_vocabs) as fh:
                type_vocabs = json.load(fh, object_pairs_hook=OrderedDict)
        self.type_vocabs = type_vocabs
        self.comparator_as_mask = comparator_as_mask
        comparators = type_vocabs.get("comparator", [])
        self.comparators = list(comparators.keys() if isinstance(comparators, dict) else comparators)
        self.discrete, self.continuous = {}, {}
        self.vocab = OrderedDict([(PAD, 0), (CLS, 1)])

        def add(tok):
            self.vocab[tok] = len(self.vocab)

        for typ, spec in type_vocabs.items():
            if typ == "comparator" or typ in POSE_TYPES:
                continue
            add(f"{typ}:MASK")
            if isinstance(spec, dict):
                self.discrete[typ] = list(spec.keys())
                for value in spec:
                    add(f"{typ}:{value}")
            elif isinstance(spec, (list, tuple)) and len(spec) == 3:
                lo, hi, bins = float(spec[0]), float(spec[1]), int(spec[2])
                self.continuous[typ] = (lo, hi, bins)
                for c in self.comparators:
                    add(f"{typ}:{c}")
                for i in range(bins):
                    add(f"{typ}:{i}")
            else:
                raise TokenizeError(f"type {typ}: cannot handle vocabulary entry {spec!r}")
        self.tokens = list(self.vocab.keys())

    def __len__(self):
        return len(self.vocab)

    def bin(self, typ, value):
        lo, hi, bins = self.continuous[typ]
        value = float(value)
        if not (math.isfinite(value) and lo <= value <= hi):
            raise TokenizeError(f"{typ} value {value} outside [{lo}, {hi}]")
        return min(int((value - lo) / ((hi - lo) / bins)), bins - 1)

    def tokenize(self, value, typ=None):
        """One (value, type) pair -> id, as the original's Tokenizer.tokenize."""
        if value in (PAD, CLS):
            return self.vocab[value]
        if typ is None:
            raise TokenizeError(f"value {value!r} needs a type")
        if typ in self.discrete:
            tok = f"{typ}:{value}"
        elif typ in self.continuous:
            if value == "MASK":
                tok = f"{typ}:MASK"
            elif value in self.comparators:
                tok = f"{typ}:MASK" if self.comparator_as_mask else f"{typ}:{value}"
            else:
                tok = f"{typ}:{self.bin(typ, value)}"
        else:
            raise TokenizeError(f"unknown type {typ!r}")
        if tok not in self.vocab:
            raise TokenizeError(f"unknown value {value!r} for type {typ!r}")
        return self.vocab[tok]

    def structure_sentence(self, shape, rotation, position_x, position_y, radius=None):
        """The 5 structure tokens. `radius` is the circle radius or half a line's length;
        tower and dinner (table setting) have none and get PAD."""
        if shape in ("circle", "line"):
            if radius is None:
                raise TokenizeError(f"a {shape} needs a radius")
            last = self.tokenize(radius, "radius")
        else:
            last = self.vocab[PAD]
        return [self.tokenize(shape, "shape"), self.tokenize(rotation, "rotation"),
                self.tokenize(position_x, "position_x"), self.tokenize(position_y, "position_y"), last]

    def selection_sentence(self, structure_ids, query, anchor=()):
        """The 9 selection tokens: 5 structure ids, the query feature, up to 3 anchor features.

        query: (type, value) for a direct feature (`("color", "red")`), `(type, None)` for
        "the same type as the anchor", or `(type, comparator)` for a relation on a continuous
        property (`("height", "less")`). anchor: (type, value) pairs of discrete features.
        """
        if len(structure_ids) != 5:
            raise TokenizeError("the structure part has 5 tokens")
        if len(anchor) > MAX_ANCHOR_FEATURES:
            raise TokenizeError(f"at most {MAX_ANCHOR_FEATURES} anchor features")
        typ, value = query
        if value is None:
            if not anchor:
                raise TokenizeError("'same as the anchor' needs anchor features")
            if typ not in self.discrete and typ not in self.continuous:
                raise TokenizeError(f"unknown type {typ!r}")
            q = self.vocab[f"{typ}:MASK"]
        else:
            q = self.tokenize(value, typ)
        ids = list(structure_ids) + [q] + [self.tokenize(v, t) for t, v in anchor]
        return ids + [self.vocab[PAD]] * (SELECTION_LENGTH - len(ids))
