"""The VUNet step and its multi-step rollout (original-code.md section 3)."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from vunet_gym.models.snet import SNet

DynamicPredictor = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""(previous-warped, current-warped) (B, 3, S, S) each -> next image: DNet, its variants, OF."""


class VUNetModel(nn.Module):
    """SNet (or an SNet variant) + DNet (or a DNet variant, or None for SNet alone).

    One step, as in the authors' node:
    ``xkp = S(prev, measured twist)``, ``gencf = S(cur, virtual)``, ``genkf = S(xkp, virtual)``,
    ``pred = D(genkf, gencf)``. Later steps shift the pair (previous <- current, current <- pred)
    and also move the previous frame with the virtual twist; with per-step twists, step k moves the
    previous frame with twist k-1 (the one that led to its successor) and both frames on with
    twist k. Then ``S(previous, twist k-1)`` at step k is exactly ``gencf`` of step k-1, so it is
    reused instead of recomputed (the outputs equal the authors' loop; ``tests/test_models.py``
    checks this against a literal transcription). Without a DNet, ``pred = S(cur, twist k)``.
    """

    def __init__(self, snet: SNet, dnet: nn.Module | DynamicPredictor | None) -> None:
        super().__init__()
        self.snet = snet
        self.dnet = dnet

    def rollout(
        self,
        prev: torch.Tensor,
        cur: torch.Tensor,
        prev_twist: torch.Tensor,
        twists: torch.Tensor,
    ) -> torch.Tensor:
        """Predict the frames after each step of each path.

        Args:
            prev, cur: (B, 3, S, S) in [-1, 1], frames t-1 and t of B scenes; (B, 3 + C, S, S)
                carries C maps of each frame (e.g. floor probabilities) after its RGB: the nets
                see the RGB, the maps are sampled and blended as the frames are.
            prev_twist: (B, 2) measured [v m/s, omega rad/s] between t-1 and t.
            twists: (B, P, K, 2) virtual twists: P candidate paths of K steps per scene.

        Returns:
            (B, P, K, 3 + C, S, S) float32, the predictions for t+1 .. t+K.
        """
        b, paths, steps = twists.shape[:3]
        per_step = twists.permute(2, 0, 1, 3).reshape(steps, b * paths, 2)  # scene-major
        preds = []
        if self.dnet is None:
            pred = self.snet.decode(self.snet.encode(cur[:, :3]), cur, per_step[0])
            preds.append(pred)
            for k in range(1, steps):
                pred = self.snet(pred, per_step[k])
                preds.append(pred)
        else:
            snet = self.snet
            prev_cur = snet.encode(torch.cat((prev[:, :3], cur[:, :3])))
            xkp = snet.decode([h[:b] for h in prev_cur], prev, prev_twist)
            xkp_features = snet.encode(xkp[:, :3])
            pair = [
                torch.cat((hc[b:].repeat_interleave(paths, 0), hk.repeat_interleave(paths, 0)))
                for hc, hk in zip(prev_cur, xkp_features, strict=True)
            ]
            images = torch.cat((cur.repeat_interleave(paths, 0), xkp.repeat_interleave(paths, 0)))
            warped = snet.decode(pair, images, per_step[0].repeat(2, 1))
            gencf, genkf = warped.chunk(2)
            pred = self.dnet(genkf, gencf)
            preds.append(pred)
            for k in range(1, steps):
                warped = snet(torch.cat((gencf, pred)), per_step[k].repeat(2, 1))
                genkf, gencf = warped.chunk(2)
                pred = self.dnet(genkf, gencf)
                preds.append(pred)
        out = torch.stack(preds, dim=1)  # (B*P, K, 3, S, S)
        return out.reshape(b, paths, steps, *out.shape[2:])
