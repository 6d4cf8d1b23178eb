"""ddfg.algos.ops: the shared tensor ops and losses, against brute force."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddfg.algos.ops import gae, masked_mean, prev_actions, td_loss


@pytest.mark.parametrize("w", [1.0, 0.5, 0.1])
def test_td_loss_is_minimised_by_the_expectile_of_the_targets(w):
    """For a constant prediction, td_loss's minimiser over a grid is the 1/(1+w) expectile
    of the unmasked targets (brute force: the root of the expectile's first-order condition);
    masked entries count for nothing."""
    g = torch.Generator().manual_seed(0)
    y = torch.randn(4, 50, generator=g) * 3
    mask = (torch.rand(4, 50, generator=g) < 0.7).float()
    grid = torch.linspace(-6, 6, 24001)
    losses = torch.stack([td_loss(torch.full_like(y, float(c)), y, mask, w) for c in grid])
    best = float(grid[losses.argmin()])
    tau, ys = 1 / (1 + w), y[mask.bool()].numpy().astype(np.float64)
    lo, hi = ys.min(), ys.max()
    for _ in range(100):  # bisection: tau E[(y-e)+] = (1-tau) E[(e-y)+]
        e = (lo + hi) / 2
        if tau * np.clip(ys - e, 0, None).sum() > (1 - tau) * np.clip(e - ys, 0, None).sum():
            lo = e
        else:
            hi = e
    assert best == pytest.approx(e, abs=1e-3)
    if w == 1.0:
        assert best == pytest.approx(ys.mean(), abs=1e-3)
    else:
        assert best > ys.mean() + 0.1  # optimistic: above the mean


def test_masked_mean_prev_actions_gae():
    x, m = torch.tensor([1.0, 2.0, 30.0]), torch.tensor([1.0, 1.0, 0.0])
    assert masked_mean(x, m) == pytest.approx(1.5)
    assert masked_mean(x, torch.zeros(3)) == 0.0
    a = torch.tensor([[[1, 2], [3, 4]]])
    assert prev_actions(a).tolist() == [[[-1, -1], [1, 2], [3, 4]]]
    delta = torch.tensor([[[1.0], [2.0], [4.0]]])
    adv = gae(delta, torch.tensor([[1.0, 1.0, 0.0]]), 0.5)
    assert adv[0, :, 0].tolist() == [2.0, 2.0, 0.0]  # 1 + 0.5 * 2; the masked step adds 0
