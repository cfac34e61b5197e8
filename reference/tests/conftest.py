import os
import warnings

import pytest
import torch

warnings.filterwarnings("ignore", message=".*enable_nested_tensor.*")
warnings.filterwarnings("ignore", message=".*mismatched key_padding_mask.*")
torch.set_num_threads(1)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GOLDEN = os.path.join(ROOT, "tests", "golden")
VOCAB = os.path.join(ROOT, "models", "type_vocabs.json")


@pytest.fixture(scope="session")
def golden_models():
    from structformer_ref.checkpoint import load_model_dir
    return {k: load_model_dir(os.path.join(GOLDEN, k)) for k in ("selection", "pose")}
