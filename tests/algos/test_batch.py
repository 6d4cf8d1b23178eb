"""The learner's batch is typed and checked: a wrong shape or dtype is named."""

from __future__ import annotations

import pytest
import torch

from ddfg import config as C
from tests.algos.helpers import HOPP3, tiny_batch


@pytest.fixture(scope="module")
def batch():
    return tiny_batch(C.load_config(None, HOPP3), n=3, store_logp=True)[1]


def test_a_replay_batch_is_consistent(batch):
    B, T1, N = batch.obs.shape[:3]
    assert batch.T == T1 - 1 and batch.lengths.max() == batch.T
    assert batch.graph_logp.shape == (B, T1, batch.adjacency.shape[-1])
    assert set(batch.tensors()) >= {"obs", "actions", "mask", "graph_logp"}


def test_a_bad_field_is_named(batch):
    with pytest.raises(
        ValueError, match=r"Batch\.mask: dtype torch\.float32, expected torch\.bool"
    ):
        batch.replace(mask=batch.mask.float())
    with pytest.raises(ValueError, match=r"Batch\.actions: shape .*expected \(3, "):
        batch.replace(actions=batch.actions[:, :-1])
    with pytest.raises(ValueError, match=r"Batch\.adjacency: shape"):
        batch.replace(adjacency=batch.adjacency[:, :, :-1])
    with pytest.raises(ValueError, match=r"Batch\.graph_logp: shape"):
        batch.replace(graph_logp=torch.zeros(1))
