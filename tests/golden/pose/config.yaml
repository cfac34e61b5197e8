random_seed: 1
device: cpu
obj_xytheta_relative: false
save_model: true
save_best_model: true
dataset:
  batch_size: 32
  max_num_shape_parameters: 5
  max_num_objects: 7
  max_num_other_objects: 5
  max_num_rearrange_features: 0
  max_num_anchor_features: 0
  num_pts: 1024
  num_workers: 4
  pin_memory: true
  use_structure_frame: true
  vocab_dir: /work/main/tests/golden/pose/type_vocabs.json
  dirs:
  - /data/structformer/examples_circle_new_objects/result
  index_dirs:
  - index_34k
model:
  name: structformer
  num_attention_heads: 8
  encoder_hidden_dim: 512
  encoder_dropout: 0.0
  encoder_activation: relu
  encoder_num_layers: 2
  structure_dropout: 0.5
  object_dropout: 0.1
  theta_loss_divide: 3
  ignore_rgb: true
training:
  learning_rate: 0.0001
  max_epochs: 200
  l2: 0.0001
  lr_restart: 3000
  warmup: 10
experiment_dir: /work/main/tests/golden/pose
