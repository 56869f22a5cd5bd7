"""A small sparse-reward point maze for the tests, and a tabular Q-learner that needs no torch.

The maze is a snake-shaped corridor on a 10 x 7 grid of 0.1-wide cells in the plane: the agent
is a point, an action moves it 0.1 along one axis, a move into a wall or off the field is
refused. Reward 1 and ``terminated`` on reaching the goal cell, else 0; ``truncated`` after
``horizon`` steps. The shortest path from the start (top left) to the goal (bottom left) is 42
moves, so a random walk of 60 steps essentially never reaches it.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

LAYOUT = (
    "S.........",
    "#########.",
    "..........",
    ".#########",
    "..........",
    "#########.",
    "G.........",
)
CELL = 0.1
MOVES = ((CELL, 0.0), (-CELL, 0.0), (0.0, CELL), (0.0, -CELL))


class PointMaze(gymnasium.Env[np.ndarray, int]):
    """The maze; the state (and the observation) is the point's position ``(x, y)``."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, horizon: int = 60) -> None:
        rows = list(reversed(LAYOUT))  # rows[i] is y in [i * CELL, (i + 1) * CELL)
        self.width, self.height = len(rows[0]) * CELL, len(rows) * CELL
        self.wall = [[c == "#" for c in row] for row in rows]

        def centre(ch: str) -> tuple[float, float]:
            (i, j) = next((i, r.index(ch)) for i, r in enumerate(rows) if ch in r)
            return ((j + 0.5) * CELL, (i + 0.5) * CELL)

        self.start, self.goal = centre("S"), centre("G")
        self.observation_space = spaces.Box(
            0.0, np.array([self.width, self.height], np.float32), dtype=np.float32
        )
        self.action_space = spaces.Discrete(4)
        self.horizon = horizon
        self.x, self.y = self.start
        self.t = 0

    def free(self, state: Any) -> bool:
        """True for a position inside the field and outside every wall."""
        x, y = float(state[0]), float(state[1])
        if not (0.0 <= x < self.width and 0.0 <= y < self.height):
            return False
        return not self.wall[int(y / CELL)][int(x / CELL)]

    def obs(self) -> np.ndarray:
        return np.array((self.x, self.y), np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.x, self.y = self.start
        self.t = 0
        return self.obs(), {}

    def set_state(self, state: np.ndarray) -> np.ndarray:
        """Put the point at ``state``; ValueError for a position that is not free."""
        if not self.free(state):
            raise ValueError(f"{state} is not a free position")
        self.x, self.y = float(state[0]), float(state[1])
        return self.obs()

    def step(self, action: int):
        dx, dy = MOVES[int(action)]
        if self.free((self.x + dx, self.y + dy)):
            self.x, self.y = self.x + dx, self.y + dy
        self.t += 1
        reached = abs(self.x - self.goal[0]) < CELL / 2 and abs(self.y - self.goal[1]) < CELL / 2
        truncated = not reached and self.t >= self.horizon
        return self.obs(), float(reached), reached, truncated, {}


def get_state(env: gymnasium.Env) -> np.ndarray:
    return env.unwrapped.obs()


def set_state(env: gymnasium.Env, state: np.ndarray) -> np.ndarray:
    return env.unwrapped.set_state(state)


def q_learning(env: gymnasium.Env, maze: PointMaze, episodes: int, seed: int) -> int | None:
    """Tabular Q-learning on the maze's cells (epsilon-greedy, ties broken at random, zero
    initial values, so the agent walks at random until its first reward). Every 10 training
    episodes the greedy policy runs once from the maze's real initial state (not counted);
    returns the training episodes until it first reaches the goal, or None within the budget.
    """
    rng = np.random.default_rng(seed)
    rand = rng.random
    q: dict[tuple[int, int], list[float]] = {}

    def values(o: np.ndarray) -> list[float]:
        c = (int(o[0] / CELL), int(o[1] / CELL))
        v = q.get(c)
        if v is None:
            v = q[c] = [0.0] * 4
        return v

    def act(v: list[float], epsilon: float) -> int:
        if rand() < epsilon:
            return int(rand() * 4)
        m = max(v)
        best = [a for a in range(4) if v[a] == m]
        return best[int(rand() * len(best))]

    def solved() -> bool:
        o, _ = maze.reset()
        for _ in range(maze.horizon):
            o, _, terminated, _, _ = maze.step(act(values(o), 0.0))
            if terminated:
                return True
        return False

    obs, _ = env.reset(seed=seed)
    for episode in range(1, episodes + 1):
        if episode > 1:
            obs, _ = env.reset()
        while True:
            v = values(obs)
            a = act(v, 0.1)
            obs, reward, terminated, truncated, _ = env.step(a)
            target = reward if terminated else reward + 0.95 * max(values(obs))
            v[a] += 0.5 * (target - v[a])
            if terminated or truncated:
                break
        if episode % 10 == 0 and solved():
            return episode
    return None


def free(state: Any) -> bool:
    """The maze's validity check (the layout is fixed, so any instance's answer)."""
    return _LAYOUT.free(state)


_LAYOUT = PointMaze()


if __name__ == "__main__":
    # Episodes until the greedy policy solves the maze, per seed, with GENE's starts (p = 0.8)
    # and from the initial state only (p = 0), as in test_gymnasium.py:
    #   python tests/point_maze.py --seeds 20 --budget 1500 [--output decoded]
    import argparse

    from gene.gymnasium import GeneStartWrapper

    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--budget", type=int, default=1500)
    parser.add_argument("--period", type=int, default=25)
    parser.add_argument("--output", default="nearest-buffered")
    parser.add_argument("--p", type=float, nargs="+", default=[0.8, 0.0])
    args = parser.parse_args()
    for p in args.p:
        solved, reached, refusal = [], 0, []
        for seed in range(args.seeds):
            maze = PointMaze()
            successes = [0]

            def success(obs: Any, reward: Any, terminated: bool, truncated: bool, info: Any) -> bool:
                successes[0] += terminated
                return terminated

            env = GeneStartWrapper(
                maze, get_state, set_state, success, valid=maze.free, period=args.period, p=p,
                output=args.output,
            )
            solved.append(q_learning(env, maze, args.budget, seed))
            reached += successes[0] > 0
            assert env.generator is not None
            refusal.append(env.generator.stats.refusal_rate)
        print(f"p = {p}: episodes to solve per seed (None: not within {args.budget}): {solved}")
        print(f"  runs that reached the goal while training: {reached} / {args.seeds}")
        print(f"  refusal rate of decoded states: {min(refusal):.2f} to {max(refusal):.2f}")
