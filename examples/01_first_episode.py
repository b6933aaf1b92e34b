# %% [markdown]
# # A first episode: the scene, the search tree, the belief
#
# One closed-loop episode of POMCPOW (SPEC §7) on the freeway of SPEC §1–5 with ρ = 0.75, drawn after a few
# steps: the scene top-down, the planner's search tree in the frame moving at the ego's speed (the paper's
# Figure 1), and the particle-filter belief over each car's aggressiveness (SPEC §6).
#
# `EXAMPLE_SIZE=tiny` (what `make test` runs) keeps the search small; leave it unset for the SPEC §7 budget.

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from lanechange import Episode, EpisodeConfig
from lanechange.core import params as P
from lanechange.core.copula import aggressiveness
from lanechange.core.planners.tree import KIND_STATE
from lanechange.core.topdown import render_rgb

TINY = os.environ.get("EXAMPLE_SIZE") == "tiny"
ITERATIONS, DEPTH, STEPS = (40, 8, 3) if TINY else (1000, 40, 8)

# %% [markdown]
# Run a few steps; `collect_tree=True` keeps each decision's tree (core.planners.tree: flat arrays).

# %%
episode = Episode(
    EpisodeConfig(planner="pomcpow", rho=0.75, lam=1.0, seed=7, iterations=ITERATIONS, depth=DEPTH, collect_tree=True)
)
for record in episode.step_n(STEPS):
    print(f"step {record.step}: {P.ACTION_NAMES[record.action]:>14}  reward {record.reward:+.1f}")
decision = episode.last_decision
print("root visits per action:", dict(zip(P.ACTION_NAMES, decision.n.tolist(), strict=True)))

# %% [markdown]
# ## The scene
# The ego is green; the other cars go from blue (timid) to red (aggressive) by their true, hidden aggressiveness.

# %%
frame = render_rgb(episode.state, episode.world.settings)
plt.figure(figsize=(10, 2.5))
plt.imshow(frame)
plt.axis("off")
plt.title(f"step {episode.steps}, distance {episode.state.distance:.0f} m")
plt.show()

# %% [markdown]
# ## The search tree
# Each state node's ego position in the frame moving at the root's ego speed (`x + (dist - dist_root) - v_e (time -
# time_root)`), joined to its parent state node and coloured by its value.

# %%
tree = decision.tree
state_nodes = np.flatnonzero(tree["kind"] == KIND_STATE)
v_root = tree["v"][0, 0]
x_frame = tree["x"][:, 0] + (tree["dist"] - tree["dist"][0]) - v_root * (tree["time"] - tree["time"][0])
y = tree["y"][:, 0]


def state_parent(node: int) -> int:
    """The state node above `node` (its action node's parent)."""
    return int(tree["parent"][tree["parent"][node]])


fig, ax = plt.subplots(figsize=(10, 3.5))
for node in state_nodes[1:]:
    up = state_parent(node)
    ax.plot([x_frame[up], x_frame[node]], [y[up], y[node]], color="0.8", lw=0.6, zorder=1)
points = ax.scatter(x_frame[state_nodes], y[state_nodes], c=tree["value"][state_nodes], cmap="RdYlGn", s=8, zorder=2)
fig.colorbar(points, label="node value")
ax.set_xlabel("x in the ego-speed frame (m)")
ax.set_ylabel("lane")
ax.set_title(f"POMCPOW tree: {len(tree['kind'])} nodes, {decision.iterations} iterations")
plt.show()

# %% [markdown]
# ## The belief
# For every car the filter tracks: the weighted histogram of its particles' aggressiveness, with the true value
# (hidden from the planner) as a black line.

# %%
belief = episode.belief
cars = [c for c in range(1, episode.state.capacity) if belief.tracks(c)]
fig, axes = plt.subplots(1, len(cars), figsize=(2.2 * len(cars), 2.2), sharey=True, squeeze=False)
truth = aggressiveness(episode.state.theta, episode.world.settings)  # the world's, hidden from the planner
for ax, c in zip(axes[0], cars, strict=True):
    counts, edges = belief.histogram(c, "aggressiveness", 10)
    ax.bar(edges[:-1], counts, width=np.diff(edges), align="edge", color="tab:blue")
    stats = belief.car_stats(c)
    ax.set_title(f"car {stats.car_id}: {stats.mean_aggressiveness:.2f} ± {stats.std_aggressiveness:.2f}", fontsize=8)
    ax.axvline(truth[c], color="black")
    ax.set_xlim(0, 1)
axes[0][0].set_ylabel("weight")
plt.tight_layout()
plt.show()
assert cars and all(abs(belief.histogram(c, "aggressiveness", 10)[0].sum() - 1.0) < 1e-9 for c in cars)
