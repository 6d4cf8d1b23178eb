"""One greedy HO-PP episode as an animation: the grid, and each step's factor graph drawn
over it (``ddfg render``).

Agents are blue discs (their index inside), live prey red squares. Each sampled factor is
a hyperedge coloured by its order: a line between the two agents of an order-2 factor, a
shaded triangle over the three of an order-3 one (an order-1 factor is a ring around its
agent). An agent choosing *catch* gets a yellow star; the title counts the step's captures
(+10 each) and failed catches (the penalty), and the return so far.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ddfg.envs.hopp import CAPTURE_REWARD, CATCH

ORDER_COLOURS = {1: "#7f7f7f", 2: "#2ca02c", 3: "#9467bd", 4: "#ff7f0e"}


@dataclass
class Frame:
    agents: np.ndarray  # int [N, 2] (row, col)
    prey: np.ndarray  # int [P, 2]
    prey_alive: np.ndarray  # bool [P]
    adjacency: np.ndarray  # bool [N, M]: the graph the step's actions were chosen on
    actions: np.ndarray  # int [N]
    reward: float  # the team reward of the step
    captures: int  # prey caught in the step
    fails: int  # failed catches (prey with 1 .. n_catchers-1 catching agents)


def record_episode(env, policy, *, seed: int = 0, greedy_graph: bool = True) -> list[Frame]:
    """Play one greedy episode (epsilon 0) of a one-env ``BatchHOPredatorPrey``."""
    if env.n_envs != 1 or not hasattr(env, "agent_positions"):
        raise ValueError("render needs a single HO-PP env (BatchHOPredatorPrey with n_envs=1)")
    gen = torch.Generator().manual_seed(seed)
    obs, state, avail = (np.array(x) for x in env.reset())  # writable copies
    hidden = policy.initial_state(1)
    prev = torch.full((1, env.n_agents), -1, dtype=torch.long)
    frames = []
    while True:
        out = policy.act(
            obs,
            state,
            avail,
            np.array(env.alive()),
            prev,
            hidden,
            greedy_graph=greedy_graph,
            generator=gen,
        )
        positions = env.agent_positions[0], env.prey_positions[0], env.prey_alive[0]
        obs, state, avail, reward, term, trunc = env.step(out.actions.numpy())
        captures = int((positions[2] & ~env.prey_alive[0]).sum())
        rest = float(reward[0]) - captures * CAPTURE_REWARD - env.time_penalty
        fails = int(round(rest / env.penalty)) if env.penalty < 0 else 0
        frames.append(
            Frame(
                *positions,
                out.adjacency[0].numpy(),
                out.actions[0].numpy(),
                float(reward[0]),
                captures,
                fails,
            )
        )
        obs, state, avail = obs.copy(), state.copy(), avail.copy()
        hidden, prev = out.hidden, out.actions.clone()
        if term[0] or trunc[0]:
            return frames


def draw(
    frames: list[Frame],
    out: str | Path,
    *,
    grid_size: int,
    fps: int = 4,
    dpi: int = 80,
    episode_steps: int | None = None,
) -> Path:
    """Write the animation (``.gif`` with pillow; ``.mp4`` needs ffmpeg) -> its path.
    ``episode_steps``: the whole episode's length when ``frames`` are its first steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.patches import Circle, Polygon, Rectangle

    out = Path(out)
    fig, ax = plt.subplots(figsize=(5.2, 5.6))
    total = np.cumsum([f.reward for f in frames])

    def centre(rc):  # (row, col) -> plot (x, y), row 0 at the top
        return rc[1] + 0.5, grid_size - rc[0] - 0.5

    def show(i: int):
        f = frames[i]
        ax.clear()
        ax.set_xlim(0, grid_size)
        ax.set_ylim(0, grid_size)
        ax.set_aspect("equal")
        ax.set_xticks(range(grid_size + 1))
        ax.set_yticks(range(grid_size + 1))
        ax.tick_params(labelbottom=False, labelleft=False, length=0)
        ax.grid(color="#dddddd", lw=0.6)
        for p, alive in zip(f.prey, f.prey_alive):
            if alive:
                x, y = centre(p)
                ax.add_patch(Rectangle((x - 0.3, y - 0.3), 0.6, 0.6, color="#d62728"))
        pts = np.array([centre(a) for a in f.agents])
        for j in range(f.adjacency.shape[1]):
            members = np.flatnonzero(f.adjacency[:, j])
            d = len(members)
            colour = ORDER_COLOURS.get(d, "black")
            if d == 1:
                ax.add_patch(Circle(pts[members[0]], 0.45, fill=False, ec=colour, lw=1))
            elif d == 2:
                ax.plot(*pts[members].T, color=colour, lw=1.5, alpha=0.7)
            elif d >= 3:
                ax.add_patch(Polygon(pts[members], closed=True, fc=colour, ec=colour, alpha=0.12))
        for i_agent, (x, y) in enumerate(pts):
            ax.add_patch(Circle((x, y), 0.32, color="#1f77b4", zorder=3))
            ax.text(
                x, y, str(i_agent), color="white", ha="center", va="center", fontsize=7, zorder=4
            )
            if f.actions[i_agent] == CATCH:
                ax.plot(
                    x + 0.3,
                    y + 0.3,
                    marker="*",
                    color="#ffbf00",
                    ms=11,
                    zorder=5,
                    markeredgecolor="black",
                    markeredgewidth=0.5,
                )
        caps, fails = f.captures, f.fails
        orders = np.bincount(f.adjacency.sum(0), minlength=4)[1:]
        ax.set_title(
            f"step {i + 1}/{episode_steps or len(frames)}  return {total[i]:.1f}\n"
            f"captures {caps}  failed catches {fails}  factors by order "
            f"{'/'.join(str(int(c)) for c in orders)}",
            fontsize=9,
        )
        return []

    anim = animation.FuncAnimation(fig, show, frames=len(frames), blit=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".gif":
        anim.save(out, writer=animation.PillowWriter(fps=fps), dpi=dpi)
    else:
        anim.save(out, writer=animation.FFMpegWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return out
