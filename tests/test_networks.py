"""The agent RNN (ddfg.method.networks.AgentRNN): sequence and step modes agree; right inputs."""

from __future__ import annotations

import pytest
import torch

from ddfg.method.networks import AgentRNN

B, T, N, O, A, H = 3, 7, 4, 5, 6, 16


def sequence(seed: int, obs_dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    if obs_dtype == torch.uint8:
        obs = torch.randint(0, 2, (B, T, N, O), generator=g, dtype=torch.uint8)
    else:
        obs = torch.randn(B, T, N, O, generator=g)
    actions = torch.randint(0, A, (B, T, N), generator=g)
    prev = torch.cat([torch.full((B, 1, N), -1, dtype=torch.long), actions[:, :-1]], 1)
    return obs, prev


def run_steps(rnn: AgentRNN, obs, prev):
    h = rnn.initial_state(obs.shape[0])
    outs = []
    for t in range(obs.shape[1]):
        normed, h = rnn.step(obs[:, t], prev[:, t], h)
        outs.append(normed)
    return torch.stack(outs, 1), h


@pytest.mark.parametrize(
    "agent_id,last_action", [(True, True), (False, True), (True, False), (False, False)]
)
@pytest.mark.parametrize("obs_dtype", [torch.float32, torch.uint8])
def test_forward_equals_repeated_step(agent_id, last_action, obs_dtype):
    torch.manual_seed(0)
    rnn = AgentRNN(O, N, A, H, agent_id=agent_id, last_action=last_action)
    obs, prev = sequence(1, obs_dtype)
    with torch.no_grad():
        seq = rnn.forward(obs, prev)
        steps, h_last = run_steps(rnn, obs, prev)
    assert seq.shape == (B, T, N, H)
    assert torch.allclose(seq, steps, atol=1e-5, rtol=1e-5)
    assert h_last.shape == (B, N, H)
    assert rnn.initial_state(B).shape == (B, N, H) and not rnn.initial_state(B).any()


def test_step_output_is_layernorm_of_raw_state():
    torch.manual_seed(0)
    rnn = AgentRNN(O, N, A, H)
    obs, prev = sequence(2)
    with torch.no_grad():
        normed, raw = rnn.step(obs[:, 0], prev[:, 0], rnn.initial_state(B))
    assert torch.allclose(normed, rnn.norm(raw))
    assert not torch.allclose(normed, raw)


def test_inputs_one_hots():
    rnn = AgentRNN(O, N, A, H)
    obs = torch.randn(2, N, O)
    prev = torch.tensor([[-1, 0, 3, 5], [2, -1, -1, 1]])
    x = rnn.inputs(obs, prev)
    assert x.shape == (2, N, O + A + N)
    assert torch.equal(x[..., :O], obs)
    onehot, ident = x[..., O : O + A], x[..., O + A :]
    for b in range(2):
        for i in range(N):
            want = torch.zeros(A)
            if prev[b, i] >= 0:
                want[prev[b, i]] = 1.0
            assert torch.equal(onehot[b, i], want), (b, i)
            assert torch.equal(ident[b, i], torch.eye(N)[i])


def test_inputs_without_extras_and_with_time_axis():
    rnn = AgentRNN(O, N, A, H, agent_id=False, last_action=False)
    obs = torch.randint(0, 2, (2, 3, N, O), dtype=torch.uint8)
    x = rnn.inputs(obs, torch.zeros(2, 3, N, dtype=torch.long))
    assert x.dtype == torch.float32 and torch.equal(x, obs.float())
    full = AgentRNN(O, N, A, H)
    prev = torch.full((2, 3, N), -1, dtype=torch.long)
    y = full.inputs(obs.float(), prev)
    assert y.shape == (2, 3, N, O + A + N)
    assert not y[..., O : O + A].any()  # no previous action: all-zero one-hot
    assert torch.equal(y[..., O + A :], torch.eye(N).expand(2, 3, N, N))


def test_agents_and_batch_entries_do_not_leak():
    """Changing one agent's observation at step t changes only that agent's hidden states,
    from t on, and only in its own batch entry."""
    torch.manual_seed(0)
    rnn = AgentRNN(O, N, A, H)
    obs, prev = sequence(3)
    obs2 = obs.clone()
    obs2[1, 3, 2] += 1.0
    with torch.no_grad():
        a, b = rnn(obs, prev), rnn(obs2, prev)
    diff = (a - b).abs().amax(-1) > 1e-6  # [B, T, N]
    want = torch.zeros(B, T, N, dtype=torch.bool)
    want[1, 3:, 2] = True
    assert torch.equal(diff, want)


def test_agent_id_distinguishes_identical_agents():
    """With agent ids, agents with identical observations get different hidden states."""
    torch.manual_seed(0)
    obs = torch.ones(1, 2, N, O)
    prev = torch.full((1, 2, N), -1, dtype=torch.long)
    with torch.no_grad():
        with_id = AgentRNN(O, N, A, H, agent_id=True)(obs, prev)
        without = AgentRNN(O, N, A, H, agent_id=False)(obs, prev)
    assert not torch.allclose(with_id[0, :, 0], with_id[0, :, 1])
    assert torch.allclose(without[0, :, 0], without[0, :, 1])
