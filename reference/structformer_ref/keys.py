"""State-dict key lists (name, shape, dtype) of the original configuration, as committed in keys/."""

import os

from .models import PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects, RearrangeObjectsPredictorPCT

KEYS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "keys")
# The contract appendix lists the original configuration with an 80-token vocabulary.
ORIGINAL_VOCAB = 80


def original_models(vocab_size=ORIGINAL_VOCAB, layers=8):
    pose = PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects(
        vocab_size, num_attention_heads=8, encoder_hidden_dim=512, encoder_dropout=0.0,
        encoder_num_layers=layers, structure_dropout=0.5, object_dropout=0.1, theta_loss_divide=3,
        ignore_rgb=True)
    selection = RearrangeObjectsPredictorPCT(
        vocab_size, num_attention_heads=8, encoder_hidden_dim=32, encoder_dropout=0.2,
        encoder_num_layers=layers)
    return {"pose_generator": pose, "selection_network": selection}


def key_lines(model):
    out = []
    for name, t in model.state_dict().items():
        dtype = str(t.dtype).replace("torch.", "")
        out.append(f"{name} {list(t.shape)} {dtype}")
    return out


def write_key_files():
    os.makedirs(KEYS_DIR, exist_ok=True)
    for name, model in original_models().items():
        with open(os.path.join(KEYS_DIR, f"{name}.txt"), "w") as fh:
            fh.write("\n".join(key_lines(model)) + "\n")


if __name__ == "__main__":
    write_key_files()
