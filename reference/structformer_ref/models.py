"""Both StructFormer networks with the original state-dict names and shapes (contract §3-5).

Forward passes take already tokenised, already padded batches; `inference.py` builds
them from unpadded objects the way the original datasets do.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.nn import Transformer, TransformerEncoder, TransformerEncoderLayer

from .pct import PointTransformerEncoderSmall
from .rotation import min_over_turns, rotation_from_6d

D_MODEL = 256


class DropoutSampler(nn.Module):
    """The original head: applies `linear` twice and never uses `linear2` (kept for the layout)."""

    def __init__(self, num_features, num_outputs, dropout_rate=0.5):
        super().__init__()
        self.linear = nn.Linear(num_features, num_features)
        self.linear2 = nn.Linear(num_features, num_features)
        self.predict = nn.Linear(num_features, num_outputs)
        self.dropout_rate = dropout_rate

    def forward(self, x, mask=None):
        """mask: explicit dropout multipliers (sampled mode, contract §5 masks). Without one, the
        dropout is random while training and off in eval mode (deterministic mode)."""
        x = F.relu(self.linear(x))
        if mask is not None:
            x = x * mask
        elif self.training and self.dropout_rate > 0:
            x = F.dropout(x, self.dropout_rate)
        x = F.relu(self.linear(x))
        return self.predict(x)


class EncoderMLP(nn.Module):
    def __init__(self, in_dim, out_dim, pt_dim=3, uses_pt=True):
        super().__init__()
        self.uses_pt = uses_pt
        d6 = 2 * out_dim
        self.encode_position = nn.Sequential(
            nn.Linear(pt_dim, in_dim), nn.LayerNorm(in_dim), nn.ReLU(),
            nn.Linear(in_dim, in_dim), nn.LayerNorm(in_dim), nn.ReLU(),
        )
        d5 = 2 * in_dim if uses_pt else in_dim
        self.fc_block = nn.Sequential(
            nn.Linear(d5, d6), nn.LayerNorm(d6), nn.ReLU(),
            nn.Linear(d6, d6), nn.LayerNorm(d6), nn.ReLU(),
            nn.Linear(d6, out_dim),
        )

    def forward(self, x, pt=None):
        if self.uses_pt:
            x = torch.cat([x, self.encode_position(pt)], dim=-1)
        return self.fc_block(x)


def causal_mask(n):
    """Additive mask: -inf above the diagonal (what the original's generate_square_subsequent_mask gives)."""
    return torch.triu(torch.full((n, n), float("-inf")), diagonal=1)


class RearrangeObjectsPredictorPCT(nn.Module):
    """Object selection network (`object_selection_network`)."""

    def __init__(self, vocab_size, num_attention_heads=8, encoder_hidden_dim=32,
                 encoder_dropout=0.2, encoder_activation="relu", encoder_num_layers=8,
                 max_num_all_objects=11):
        super().__init__()
        self.object_encoder = PointTransformerEncoderSmall(output_dim=256, input_dim=6, mean_center=True)
        self.mlp = EncoderMLP(256, 240, uses_pt=False)
        self.word_embeddings = nn.Embedding(vocab_size, 240, padding_idx=0)
        self.token_type_embeddings = nn.Embedding(2, 8)
        self.position_embeddings = nn.Embedding(max_num_all_objects, 8)
        layer = TransformerEncoderLayer(D_MODEL, num_attention_heads, encoder_hidden_dim,
                                        encoder_dropout, encoder_activation)
        self.encoder = TransformerEncoder(layer, encoder_num_layers, enable_nested_tensor=False)
        self.rearrange_object_fier = nn.Sequential(
            nn.Linear(256, 256), nn.LayerNorm(256), nn.ReLU(),
            nn.Linear(256, 128), nn.LayerNorm(128), nn.ReLU(),
            nn.Linear(128, 1),
        )

    def encode_pc(self, xyzs, rgbs, groups=None):
        """Object embeddings [..., 240] of clouds xyzs/rgbs [..., P, 3] (groups: see pct.py)."""
        lead, n_pts = xyzs.shape[:-2], xyzs.shape[-2]
        centre, feat = self.object_encoder(xyzs.reshape(-1, n_pts, 3), rgbs.reshape(-1, n_pts, 3), groups)
        return self.mlp(feat, centre).reshape(lead + (-1,))

    def forward(self, xyzs, rgbs, object_pad_mask, sentence, sentence_pad_mask, obj_emb=None):
        """xyzs/rgbs [B, O, P, 3]; masks are bool, True = padding; sentence [B, L] ids -> logits [B, O].

        obj_emb: precomputed `encode_pc` embeddings [B, O, 240] (xyzs/rgbs are then unused)."""
        bsz, n_obj = object_pad_mask.shape
        obj = self.encode_pc(xyzs, rgbs) if obj_emb is None else obj_emb
        words = self.word_embeddings(sentence)
        n_words = sentence.shape[1]
        position_index = torch.cat([torch.arange(n_words), torch.arange(n_obj)]).expand(bsz, -1)
        type_index = torch.cat([torch.zeros(n_words, dtype=torch.long),
                                torch.ones(n_obj, dtype=torch.long)]).expand(bsz, -1)
        seq = torch.cat([torch.cat([words, obj], dim=1),
                         self.position_embeddings(position_index),
                         self.token_type_embeddings(type_index)], dim=-1)
        pad = torch.cat([sentence_pad_mask, object_pad_mask], dim=1)
        enc = self.encoder(seq.transpose(0, 1), src_key_padding_mask=pad).transpose(0, 1)
        return self.rearrange_object_fier(enc[:, -n_obj:, :]).squeeze(-1)


class PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects(nn.Module):
    """Pose generator (`structformer`)."""

    def __init__(self, vocab_size, num_attention_heads=8, encoder_hidden_dim=512,
                 encoder_dropout=0.0, encoder_activation="relu", encoder_num_layers=8,
                 structure_dropout=0.5, object_dropout=0.1, theta_loss_divide=None, ignore_rgb=True):
        super().__init__()
        self.theta_loss_divide = theta_loss_divide
        self.ignore_rgb = ignore_rgb
        self.object_encoder = PointTransformerEncoderSmall(output_dim=256, input_dim=3 if ignore_rgb else 6,
                                                           mean_center=True)
        self.mlp = EncoderMLP(256, 240, uses_pt=True)
        self.position_encoder = nn.Sequential(nn.Linear(3 + 3 * 3, 120))
        self.start_token_embeddings = nn.Embedding(1, 240)
        self.point_cloud_downscale = nn.Linear(240, 120)
        self.word_embeddings = nn.Embedding(vocab_size, 240, padding_idx=0)
        # 0 word, 1 other object, 2 query object, 3 structure
        self.token_type_embeddings = nn.Embedding(4, 8)
        self.position_embeddings = nn.Embedding(7, 8)
        self.encoder = Transformer(d_model=D_MODEL, nhead=num_attention_heads,
                                   num_encoder_layers=encoder_num_layers,
                                   num_decoder_layers=encoder_num_layers,
                                   dim_feedforward=encoder_hidden_dim, dropout=encoder_dropout,
                                   activation=encoder_activation)
        self.struct_dist = DropoutSampler(256, 3 + 6, dropout_rate=structure_dropout)
        self.obj_dist = DropoutSampler(256, 3 + 6, dropout_rate=object_dropout)

    def encode_pc(self, xyzs, rgbs, groups=None):
        """Object embeddings [..., 240] of clouds xyzs [..., P, 3] (groups: see pct.py)."""
        lead, n_pts = xyzs.shape[:-2], xyzs.shape[-2]
        flat = xyzs.reshape(-1, n_pts, 3)
        centre, feat = self.object_encoder(flat, None if self.ignore_rgb else rgbs.reshape(-1, n_pts, 3), groups)
        return self.mlp(feat, centre).reshape(lead + (-1,))

    def forward(self, xyzs, rgbs, object_pad_mask, other_xyzs, other_rgbs, other_object_pad_mask,
                sentence, sentence_pad_mask, struct_pose_inputs, obj_pose_inputs,
                struct_mask=None, obj_masks=None, obj_emb=None, other_emb=None):
        """One full pass (the original's procedure).

        xyzs [B, Nq, P, 3] (query, padded), other_xyzs [B, No, P, 3]; pad masks bool, True = pad;
        sentence [B, 5]; struct_pose_inputs [B, 12], obj_pose_inputs [B, Nq, 12] (12-number poses);
        struct_mask [B, 256], obj_masks [B, Nq, 256]: sampled-mode dropout multipliers or None.
        obj_emb [B, Nq, 240], other_emb [B, No, 240]: precomputed `encode_pc` embeddings (the
        clouds are then unused), so training can encode only the real objects.
        Returns raw head outputs struct [B, 9] and objects [B, Nq, 9].
        """
        bsz, n_q = object_pad_mask.shape
        n_o = other_object_pad_mask.shape[1]
        n_w = sentence.shape[1]
        if obj_emb is None:
            obj_emb = self.encode_pc(xyzs, rgbs)
        if other_emb is None:
            other_emb = self.encode_pc(other_xyzs, other_rgbs)

        # decoder slot k+1 gets the pose of slot k (structure first) and query object k's embedding
        poses_in = torch.cat([struct_pose_inputs[:, None, :], obj_pose_inputs], dim=1)
        pose_emb = self.position_encoder(poses_in)
        tgt_obj = torch.cat([pose_emb[:, :-1, :], self.point_cloud_downscale(obj_emb)], dim=-1)
        start = self.start_token_embeddings(torch.zeros(bsz, 1, dtype=torch.long))
        tgt = torch.cat([start, tgt_obj], dim=1)

        position_index = torch.cat([torch.arange(n_w), torch.arange(n_o), torch.arange(n_q)]).expand(bsz, -1)
        type_index = torch.cat([torch.zeros(n_w, dtype=torch.long), torch.ones(n_o, dtype=torch.long),
                                torch.full((n_q,), 2, dtype=torch.long)]).expand(bsz, -1)
        pos_emb = self.position_embeddings(position_index)
        type_emb = self.token_type_embeddings(type_index)
        src = torch.cat([torch.cat([self.word_embeddings(sentence), other_emb, obj_emb], dim=1),
                         pos_emb, type_emb], dim=-1)
        src_pad = torch.cat([sentence_pad_mask, other_object_pad_mask, object_pad_mask], dim=1)

        struct_pos = self.position_embeddings(torch.zeros(bsz, 1, dtype=torch.long))
        struct_type = self.token_type_embeddings(torch.full((bsz, 1), 3, dtype=torch.long))
        tgt = torch.cat([tgt, torch.cat([struct_pos, pos_emb[:, -n_q:, :]], dim=1),
                         torch.cat([struct_type, type_emb[:, -n_q:, :]], dim=1)], dim=-1)
        tgt_pad = torch.cat([torch.zeros(bsz, 1, dtype=torch.bool), object_pad_mask], dim=1)

        out = self.encoder(src=src.transpose(0, 1), tgt=tgt.transpose(0, 1), tgt_mask=causal_mask(n_q + 1),
                           src_key_padding_mask=src_pad, tgt_key_padding_mask=tgt_pad,
                           memory_key_padding_mask=src_pad).transpose(0, 1)
        struct_out = self.struct_dist(out[:, 0, :], struct_mask)
        obj_out = self.obj_dist(out[:, 1:, :], obj_masks)
        return struct_out, obj_out

    @staticmethod
    def to_pose12(raw):
        """Raw head output [..., 9] -> pose [..., 12] (x, y, z, R row-major)."""
        rot = rotation_from_6d(raw[..., 3:9])
        return torch.cat([raw[..., :3], rot.reshape(rot.shape[:-2] + (9,))], dim=-1)

    def criterion(self, struct_pred, obj_pred, struct_gt, obj_gt, obj_valid, pos_weight=1.0,
                  struct_pos_weight=None, obj_symmetry=None, sym_min=False, asym_rot_weight=1.0):
        """The original loss: one MSE per output key (x, y, z, rotation) summed, rotation MSE
        divided by theta_loss_divide, padded objects ignored. pos_weight scales the position
        MSEs (original: 1), a float or one weight per object slot [B, Q]; struct_pos_weight, if
        given, the structure's instead.

        Not original, with obj_symmetry [B, Q]: sym_min makes an n-fold object's rotation error
        the smallest over its n equivalent labels R_k Rz(2 pi m / n). The data's canonical label
        (yaw nearest 0, within (-pi/n, pi/n]) jumps by 2 pi / n where a turn crosses the
        boundary, and near it the plain MSE can only be met by averaging two far-apart labels;
        the minimum has no such jump. asym_rot_weight scales asymmetric (symmetry 1) objects'
        rotation errors, the ones whose front and back must be told apart."""
        div = self.theta_loss_divide or 1.0
        spw = pos_weight if struct_pos_weight is None else struct_pos_weight
        sp, sg = self.to_pose12(struct_pred), struct_gt
        loss = spw * ((sp[:, :3] - sg[:, :3]) ** 2).mean(dim=0).sum() + ((sp[:, 3:] - sg[:, 3:]) ** 2).mean() / div
        if not bool(obj_valid.any()):
            return loss
        op, og = self.to_pose12(obj_pred)[obj_valid], obj_gt[obj_valid]
        if torch.is_tensor(pos_weight):  # one weight per object [B, Q]
            loss = loss + (pos_weight[obj_valid] * ((op[:, :3] - og[:, :3]) ** 2).sum(dim=-1)).mean()
        else:
            loss = loss + pos_weight * ((op[:, :3] - og[:, :3]) ** 2).mean(dim=0).sum()
        per_obj = ((op[:, 3:] - og[:, 3:]) ** 2).mean(dim=-1)               # [N]
        if obj_symmetry is not None:
            sym = obj_symmetry[obj_valid]
            if sym_min:
                rp = op[:, 3:].reshape(-1, 3, 3)
                per_obj = min_over_turns(lambda g: ((rp - g) ** 2).flatten(1).mean(dim=-1),
                                         og[:, 3:].reshape(-1, 3, 3), sym, per_obj)
            if asym_rot_weight != 1.0:
                per_obj = per_obj * torch.where(sym == 1, asym_rot_weight, 1.0)
        return loss + per_obj.mean() / div
