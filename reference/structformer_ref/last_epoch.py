"""A model directory whose model.tar is a training run's LAST epoch instead of its best by
validation loss:

    python -m structformer_ref.last_epoch RUN_DIR OUT_DIR

`train` keeps the best epoch in RUN_DIR/model.tar and the last in RUN_DIR/last.tar (with the
optimizer state and any auxiliary head); OUT_DIR gets last.tar's epoch in the original
layout ({epoch, model_state_dict, optimizer_state_dict, scheduler_state_dict}) and the run's
config.yaml, type_vocabs.json, log.csv and train_args.json.
"""

import os
import shutil
import sys

import torch

KEYS = ("epoch", "model_state_dict", "optimizer_state_dict", "scheduler_state_dict")
FILES = ("config.yaml", "type_vocabs.json", "log.csv", "train_args.json")


def last_epoch_dir(src, dst):
    os.makedirs(dst, exist_ok=True)
    ck = torch.load(os.path.join(src, "last.tar"), map_location="cpu", weights_only=False)
    torch.save({k: ck[k] for k in KEYS}, os.path.join(dst, "model.tar"))
    for f in FILES:
        shutil.copy(os.path.join(src, f), dst)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        raise SystemExit(__doc__)
    last_epoch_dir(*argv)


if __name__ == "__main__":
    main()
