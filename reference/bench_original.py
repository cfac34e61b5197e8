"""Time the ORIGINAL StructFormer code (wliu88/StructFormer, not part of this repository) on the
benchmark inputs, on CPU, one thread, and optionally ONNX Runtime on an ONNX export of the
original selection network.

    python reference/bench_original.py --checkout PATH [--repeats 5] [--json OUT] [--onnx]

PATH is a checkout of wliu88/StructFormer (the directory holding `src/structformer/`); it may
also be given as $STRUCTFORMER_ORIGINAL. Nothing of it is copied here: its model classes and
its `infer_once` helpers are imported from PATH and run unchanged, except that

- `open3d`, `tqdm` and the other display/data packages its modules import at the top
  (`cv2`, `h5py`, `trimesh`, `PIL`, `sklearn`, `matplotlib`, `torchvision`, `omegaconf`,
  `warmup_scheduler`) are replaced by empty stub modules in `sys.modules` before the import:
  none of them is used on the timed path;
- `structformer.utils.rotation_continuity.normalize_vector`, whose clamp constant is
  `torch.FloatTensor([1e-8]).cuda()`, is replaced by the same computation on the CPU.

Inputs are those of the Rust criterion benchmarks (`benches/inference.rs`): golden cases
`sel_max_objects_relational` (11 objects, its sentence) and `pose_max_objects` (7 query + 5 other
objects, its sentence), 1024 points per object. The models are built in the original
configuration (configs/object_selection_network.yaml and configs/structformer.yaml: 8 layers,
8 heads, feed-forward 32 for selection and 512 for poses, pose dropout 0.5 / 0.1, ignore_rgb)
with torch's default random initialisation (timing does not depend on the weights).

Pose decoding is the original's: `scripts/run_full_pipeline.py` calls
`PriorInference.limited_batch_inference` once for the structure pose and once per query object,
on a batch of B copies of the scene ("beam"), and each call is one full forward pass through
`training.train_structformer.infer_once`; each prediction is written into the next pass's pose
inputs. The datum -> tensor conversion of the original's dataset class (which needs the
original's data files) is replaced by writing the predictions into the input tensors directly,
which is all it does for these keys. Selection is `training.train_object_selection_network.
infer_once` on the padded scene (11 objects, as the original dataset pads).

Prints the median wall time of each benchmark in ms (names as in the criterion groups).
"""

import argparse
import importlib.abc
import importlib.machinery
import json
import os
import sys
import types
import warnings

import torch

# load/timed as the PyTorch reference's timer uses them. Importing it loads structformer_ref
# (torch and numpy only: none of the STUBBED packages, no name the original imports) and puts
# reference/ on sys.path, which the script's own directory already is.
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_reference import load, timed  # noqa: E402

warnings.filterwarnings("ignore")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STUBBED = ("open3d", "tqdm", "cv2", "h5py", "trimesh", "PIL", "sklearn", "matplotlib", "torchvision",
           "omegaconf", "warmup_scheduler")
VOCAB_SIZE = 111  # as reference/bench_reference.py; only the embedding table's row count


class _Anything:
    """Stands for any attribute of a stubbed package (a class, a function, a constant)."""

    def __init__(self, *a, **k):
        pass

    def __call__(self, *a, **k):
        return _Anything()

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return _Anything()

    def __mro_entries__(self, bases):
        return (object,)


def _stub_attr(name):
    if name.startswith("__"):  # no __file__ etc.: inspect and importlib treat it as a plain module
        raise AttributeError(name)
    return _Anything()


class _StubFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in STUBBED:
            return importlib.machinery.ModuleSpec(name, self, is_package=True)
        return None

    def create_module(self, spec):
        m = types.ModuleType(spec.name)
        m.__path__ = []
        m.__getattr__ = _stub_attr
        return m

    def exec_module(self, module):
        pass


def import_original(checkout):
    src = os.path.join(checkout, "src")
    if not os.path.isfile(os.path.join(src, "structformer", "models", "object_selection_network.py")):
        sys.exit(f"error: {checkout} is not a checkout of wliu88/StructFormer (no src/structformer/models/); "
                 "clone it and pass --checkout DIR or set STRUCTFORMER_ORIGINAL")
    for name in list(sys.modules):
        if name.split(".")[0] in STUBBED:
            del sys.modules[name]
    sys.meta_path.insert(0, _StubFinder())
    sys.path.insert(0, src)
    import structformer.utils.rotation_continuity as rc

    def normalize_vector(v, return_mag=False):  # the original's, with its clamp constant on the CPU
        mag = torch.clamp_min(torch.sqrt(v.pow(2).sum(1)), 1e-8)
        out = v / mag.view(-1, 1).expand(v.shape[0], v.shape[1])
        return (out, mag) if return_mag else out

    rc.normalize_vector = normalize_vector
    import structformer.training.train_object_selection_network as sel_train
    import structformer.training.train_structformer as pose_train
    from structformer.models.object_selection_network import RearrangeObjectsPredictorPCT
    from structformer.models.pose_generation_network import \
        PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects as PoseNet
    return types.SimpleNamespace(sel_train=sel_train, pose_train=pose_train, SelNet=RearrangeObjectsPredictorPCT,
                                 PoseNet=PoseNet)


def selection_batch(s, max_objects=11):
    """The original ObjectSetReferDataset's tensors for one scene (objects padded to 11)."""
    n, p = s["xyzs"].shape[:2]
    # collate_fn concatenates the clouds of a batch: [B * objects, points, 3]
    xyzs, rgbs = torch.zeros(max_objects, p, 3), torch.zeros(max_objects, p, 3)
    xyzs[:n], rgbs[:n] = s["xyzs"], s["rgbs"]
    sentence = s["sentence"].long().view(1, -1)
    ls = sentence.shape[1]
    return {
        "xyzs": xyzs, "rgbs": rgbs,
        "object_pad_mask": torch.tensor([[0] * n + [1] * (max_objects - n)]),
        "sentence": sentence, "sentence_pad_mask": (sentence == 0).long(),
        "token_type_index": torch.tensor([[0] * ls + [1] * max_objects]),
        "position_index": torch.tensor([list(range(ls)) + list(range(max_objects))]),
        "rearrange_obj_labels": torch.zeros(1, max_objects),
    }


def pose_batch(p, beam, max_q=7, max_o=5):
    """The original SequenceDataset's test tensors (prepare_test_data + collate_fn) for one scene,
    repeated `beam` times as run_full_pipeline.py's beam_data."""
    nq, pts = p["xyzs"].shape[:2]
    no = p["other_xyzs"].shape[0]
    qx, ox = torch.zeros(max_q, pts, 3), torch.zeros(max_o, pts, 3)
    qx[:nq], ox[:no] = p["xyzs"], p["other_xyzs"]
    sentence = p["sentence"].long()
    ls = sentence.shape[0]
    b = {
        "xyzs": qx, "rgbs": torch.zeros_like(qx), "object_pad_mask": torch.tensor([0] * nq + [1] * (max_q - nq)),
        "other_xyzs": ox, "other_rgbs": torch.zeros_like(ox),
        "other_object_pad_mask": torch.tensor([0] * no + [1] * (max_o - no)),
        "sentence": sentence, "sentence_pad_mask": (sentence == 0).long(),
        "token_type_index": torch.tensor([0] * ls + [1] * max_o + [2] * max_q),
        "position_index": torch.tensor(list(range(ls)) + list(range(max_o)) + list(range(max_q))),
        "struct_position_index": torch.tensor([0]), "struct_token_type_index": torch.tensor([3]),
        "struct_pad_mask": torch.tensor([0]),
        "obj_x_inputs": torch.zeros(max_q), "obj_y_inputs": torch.zeros(max_q), "obj_z_inputs": torch.zeros(max_q),
        "obj_theta_inputs": torch.zeros(max_q, 9),
        "struct_x_inputs": torch.zeros(1), "struct_y_inputs": torch.zeros(1), "struct_z_inputs": torch.zeros(1),
        "struct_theta_inputs": torch.zeros(1, 9),
    }
    clouds = ("xyzs", "rgbs", "other_xyzs", "other_rgbs")  # collate_fn concatenates these, stacks the rest
    return {k: v.repeat((beam,) + (1,) * (v.dim() - 1)) if k in clouds else
            v.unsqueeze(0).expand((beam,) + v.shape).contiguous() for k, v in b.items()}, nq


def decode(orig, model, cfg, p, beam):
    """run_full_pipeline.py's autoregressive decoding: the structure pose, then each query object."""
    batch, nq = pose_batch(p, beam)

    def step():
        pr = orig.pose_train.infer_once(cfg, model, batch, "cpu")
        obj = torch.cat([torch.cat(pr[k], 0) for k in
                         ("obj_x_outputs", "obj_y_outputs", "obj_z_outputs", "obj_theta_outputs")], 1)
        st = torch.cat([torch.cat(pr[k], 0) for k in
                        ("struct_x_inputs", "struct_y_inputs", "struct_z_inputs", "struct_theta_inputs")], 1)
        return st.numpy(), obj.numpy().reshape(beam, -1, obj.shape[-1])

    st, _ = step()
    batch["struct_x_inputs"][:, 0] = torch.from_numpy(st[:, 0])
    batch["struct_y_inputs"][:, 0] = torch.from_numpy(st[:, 1])
    batch["struct_z_inputs"][:, 0] = torch.from_numpy(st[:, 2])
    batch["struct_theta_inputs"][:, 0] = torch.from_numpy(st[:, 3:])
    for i in range(nq):
        _, obj = step()
        batch["obj_x_inputs"][:, i] = torch.from_numpy(obj[:, i, 0])
        batch["obj_y_inputs"][:, i] = torch.from_numpy(obj[:, i, 1])
        batch["obj_z_inputs"][:, i] = torch.from_numpy(obj[:, i, 2])
        batch["obj_theta_inputs"][:, i] = torch.from_numpy(obj[:, i, 3:])
    return st, obj


def onnx_selection(sel, sb, repeats, path):
    """Export the original selection network (its forward, FPS and kNN included) and time it in
    ONNX Runtime with one intra-op thread."""
    import onnxruntime as ort
    names = ["xyzs", "rgbs", "object_pad_mask", "sentence", "sentence_pad_mask", "token_type_index", "position_index"]
    args = tuple(sb[k] for k in names)

    class Logits(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, *a):
            return self.m(*a)["rearrange_obj_labels"]

    torch.onnx.export(Logits(sel), args, path, input_names=names, output_names=["logits"], dynamo=False,
                      opset_version=17)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    feed = {n: a.numpy() for n, a in zip(names, args)}
    feed = {i.name: feed[i.name] for i in sess.get_inputs()}  # the exporter drops inputs it folds away
    return timed(lambda: sess.run(None, feed), repeats), ort.__version__, os.path.getsize(path)


@torch.no_grad()
def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkout", default=os.environ.get("STRUCTFORMER_ORIGINAL"),
                    help="checkout of wliu88/StructFormer (default: $STRUCTFORMER_ORIGINAL)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", help="also write the results here")
    ap.add_argument("--onnx", action="store_true", help="also time ONNX Runtime on the exported selection network")
    ap.add_argument("--onnx-path", default=os.path.join(ROOT, "target", "original_selection.onnx"))
    a = ap.parse_args()
    if not a.checkout:
        ap.error("no checkout: pass --checkout DIR or set STRUCTFORMER_ORIGINAL")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    orig = import_original(a.checkout)
    quiet = open(os.devnull, "w")
    so, sys.stdout = sys.stdout, quiet  # the original constructors print their settings
    try:
        sel = orig.SelNet(VOCAB_SIZE, num_attention_heads=8, encoder_hidden_dim=32, encoder_dropout=0.2,
                          encoder_activation="relu", encoder_num_layers=8, use_focal_loss=True, focal_loss_gamma=2)
        pose = orig.PoseNet(VOCAB_SIZE, num_attention_heads=8, encoder_hidden_dim=512, encoder_dropout=0.0,
                            encoder_activation="relu", encoder_num_layers=8, structure_dropout=0.5,
                            object_dropout=0.1, theta_loss_divide=3, ignore_rgb=True)
    finally:
        sys.stdout = so
    sel.eval(), pose.eval()
    cfg = types.SimpleNamespace()  # infer_once reads nothing from cfg
    s, p = load("sel_max_objects_relational"), load("pose_max_objects")
    sb = selection_batch(s)
    one = s["xyzs"][:1], s["rgbs"][:1]
    select = lambda: orig.sel_train.infer_once(sel, sb, "cpu")  # noqa: E731
    results = {
        "pct_one_object": timed(lambda: sel.object_encoder(*one), a.repeats),
        "selection_11_objects": timed(select, a.repeats),
        "pose_7q_5o_b1": timed(lambda: decode(orig, pose, cfg, p, 1), a.repeats),
        "pose_7q_5o_b8": timed(lambda: decode(orig, pose, cfg, p, 8), a.repeats),
    }
    results["full_pipeline"] = timed(lambda: (select(), decode(orig, pose, cfg, p, 1)), a.repeats)
    info = {"unit": "ms", "threads": 1, "torch": torch.__version__, "code": "wliu88/StructFormer",
            "results": results}
    if a.onnx:
        os.makedirs(os.path.dirname(a.onnx_path), exist_ok=True)
        ms, ver, size = onnx_selection(sel, sb, a.repeats, a.onnx_path)
        info["onnx"] = {"selection_11_objects": ms, "onnxruntime": ver, "network": "original selection network",
                        "bytes": size}
    for k, v in results.items():
        print(f"{k:24s} {v:9.1f} ms")
    if a.onnx:
        print(f"{'onnx selection_11_objects':24s} {info['onnx']['selection_11_objects']:9.1f} ms")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(info, fh, indent=1)


if __name__ == "__main__":
    main()
