"""gene.gymnasium.GeneStartWrapper on the point maze of point_maze.py: Gymnasium's checker,
seeding, what it observes and sets, bad arguments, and the run that makes the sparse maze
solvable."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import (
    env_reset_passive_checker,
    env_step_passive_checker,
)

import gene
from gene.gymnasium import GeneStartWrapper
from point_maze import PointMaze, free, get_state, q_learning, set_state


def wrap(maze: PointMaze | None = None, **kwargs) -> GeneStartWrapper:
    maze = maze or PointMaze()
    return GeneStartWrapper(maze, get_state, set_state, valid=maze.free, **kwargs)


def random_run(env: GeneStartWrapper, episodes: int, seed: int) -> list[tuple]:
    """Random actions; each reset's (observation, generated?)."""
    env.action_space.seed(seed)
    resets = []
    for e in range(episodes):
        obs, info = env.reset(seed=seed if e == 0 else None)
        resets.append((obs.tolist(), info["gene_generated_start"]))
        while True:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                break
    return resets


def test_passes_gymnasiums_env_checker():
    # The checker's determinism checks (same seed, same first observation) hold before the
    # first refit; after it, starts change from episode to episode by design (a curriculum), so
    # a trained wrapper is checked with the checker's passive parts below.
    with warnings.catch_warnings():
        # check_env advises checking the unwrapped env; the wrapper is what is checked here.
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version.*")
        check_env(wrap(), skip_render_check=True)
        # Also with Gymnasium's own wrappers (TimeLimit inside, order enforcing outside).
        maze = PointMaze(horizon=1000)
        inner = gymnasium.wrappers.TimeLimit(maze, max_episode_steps=40)
        outer = gymnasium.wrappers.OrderEnforcing(
            GeneStartWrapper(inner, get_state, set_state, valid=maze.free)
        )
        check_env(outer, skip_render_check=True)
        # A registered env: gymnasium.make's stack, and the checker's rebuild from env.spec.
        gymnasium.register("gene-test/PointMaze-v0", entry_point=PointMaze, max_episode_steps=60)
        try:
            env = GeneStartWrapper(
                gymnasium.make("gene-test/PointMaze-v0"), get_state, set_state, valid=free, period=50
            )
            check_env(env, skip_render_check=True)
            rebuilt = env.spec.make()
            assert isinstance(rebuilt, GeneStartWrapper) and rebuilt.generator is None
            rebuilt.reset(seed=0)
            assert rebuilt.generator.config["period"] == 50
            # A given generator is rebuilt as a new one with its settings.
            g = gene.Generator(2, period=7, seed=3)
            env = GeneStartWrapper(
                gymnasium.make("gene-test/PointMaze-v0"), get_state, set_state, generator=g
            )
            rebuilt = env.spec.make()
            rebuilt.reset()
            assert rebuilt.generator is not g and rebuilt.generator.config == g.config
        finally:
            del gymnasium.registry["gene-test/PointMaze-v0"]


def test_a_trained_wrapper_still_gives_valid_observations():
    env = wrap(period=10, p=1.0)
    random_run(env, 10, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the passive checker reports through warnings
        obs, info = env_reset_passive_checker(env, seed=None)
        assert info["gene_generated_start"] and obs in env.observation_space
        env_step_passive_checker(env, env.action_space.sample())


def test_observes_every_step_and_ends_every_episode():
    env = wrap(period=1000)
    steps = 0
    for e in range(7):
        env.reset(seed=3 if e == 0 else None)
        while True:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps += 1
            if terminated or truncated:
                break
    stats = env.generator.stats
    assert stats.episodes == 7 and stats.refits == 0
    # Every state: the start of each episode and the state after each step.
    assert stats.failed_buffered + stats.successful_buffered == steps + 7
    # An episode cut short by reset counts as a failed one.
    env.reset()
    env.step(0)
    env.reset()
    assert env.generator.stats.episodes == 8
    assert env.generator.stats.failed_buffered == stats.failed_buffered + 2


def test_resets_into_generated_starts_with_probability_p():
    maze = PointMaze()
    env = wrap(maze, period=10, p=1.0, seed=0, output="nearest-buffered")
    random_run(env, 10, seed=1)  # the 10th episode refits
    starts = env.generator.starts
    assert len(starts) == 10
    # Each reset also ends the episode before it (empty here): 9 more stay within the period.
    for i in range(9):
        obs, info = env.reset()
        assert info["gene_generated_start"] is True
        np.testing.assert_array_equal(obs, starts[i])
        assert (maze.x, maze.y) == (float(starts[i][0]), float(starts[i][1]))
    never = wrap(period=10, p=0.0)
    random_run(never, 10, seed=1)
    obs, info = never.reset()
    assert info["gene_generated_start"] is False
    np.testing.assert_array_equal(obs, np.float32(PointMaze().start))


def test_same_seed_same_starts():
    a = random_run(wrap(period=10), 40, seed=11)
    b = random_run(wrap(period=10), 40, seed=11)
    c = random_run(wrap(period=10), 40, seed=12)
    assert a == b
    assert sum(generated for _, generated in a) > 0  # the runs did use generated starts
    assert a != c


def test_the_first_reset_seeds_the_generator_unless_given_one():
    env = wrap(period=10)
    env.reset(seed=42)
    assert env.generator.config["seed"] == 42
    env = wrap(period=10, seed=7)
    env.reset(seed=42)
    assert env.generator.config["seed"] == 7
    env = wrap(period=10)
    env.reset()
    assert env.generator.config["seed"] == 0
    # A NumPy integer seed, as Generator takes it.
    env = wrap(period=10, seed=np.uint64(2**64 - 1))
    env.reset(seed=42)
    assert env.generator.config["seed"] == 2**64 - 1
    g = gene.Generator(2, period=10, seed=5)
    env = GeneStartWrapper(PointMaze(), get_state, set_state, generator=g)
    assert env.generator is g
    env.reset(seed=1)
    assert env.generator is g and g.stats.episodes == 0


def test_bad_arguments():
    maze = PointMaze()
    with pytest.raises(TypeError):
        GeneStartWrapper(maze, None, set_state)
    with pytest.raises(TypeError):
        GeneStartWrapper(maze, get_state, "set")
    with pytest.raises(TypeError):
        GeneStartWrapper(maze, get_state, set_state, success=1)
    with pytest.raises(TypeError):
        GeneStartWrapper(maze, get_state, set_state, generator=gene.Generator(2), period=5)
    with pytest.raises(TypeError):
        GeneStartWrapper(maze, get_state, set_state, generator="g")
    with pytest.raises(TypeError):
        GeneStartWrapper(maze, get_state, set_state, state_dim=2)
    with pytest.raises(ValueError):
        GeneStartWrapper(maze, get_state, set_state, seed=-1)
    with pytest.raises(TypeError):
        GeneStartWrapper(maze, get_state, set_state, seed=True)
    with pytest.raises(TypeError):
        GeneStartWrapper(maze, get_state, set_state, seed=1.0)
    # Generator settings are checked when the generator is made, at the first reset.
    with pytest.raises(ValueError):
        GeneStartWrapper(maze, get_state, set_state, period=0).reset(seed=0)
    with pytest.raises(ValueError):
        GeneStartWrapper(maze, lambda env: np.zeros((2, 2)), set_state).reset(seed=0)
    with pytest.raises(ValueError):
        GeneStartWrapper(maze, lambda env: [float("nan"), 0.0], set_state).reset(seed=0)
    # A state of another size than the generator's.
    env = GeneStartWrapper(maze, get_state, set_state, generator=gene.Generator(3))
    with pytest.raises(ValueError):
        env.reset(seed=0)


def test_custom_success():
    # Success = any episode that got past x = 0.5 (no episode terminates here).
    maze = PointMaze()
    env = GeneStartWrapper(
        maze,
        get_state,
        set_state,
        success=lambda obs, reward, terminated, truncated, info: bool(obs[0] > 0.5),
        period=1000,
    )
    env.reset(seed=0)
    for a in [0] * 9 + [1] * 51:  # right to x = 0.95, then left: truncated at 60 steps
        _, _, terminated, truncated, _ = env.step(a)
    assert truncated and not terminated
    # The episode's last state is x = 0.05 < 0.5: a failure by the callable's own verdict.
    assert env.generator.stats.failed_buffered == 61
    env.reset()
    for a in [0] * 60:
        env.step(a)
    assert env.generator.stats.successful_buffered == 61


def test_generated_starts_make_the_sparse_maze_solvable():
    """The task's test: the same Q-learner, budget and seeds, with GENE's starts (p = 0.8)
    and with the maze's own initial state only (p = 0): only the first solves the maze from
    its real initial state. Measured over seeds 0..19: GENE solved it in 480 to 780 episodes;
    from the initial state only, no run reached the goal once in 1,500 episodes."""
    budget, seed = 1200, 0
    gene_maze, plain_maze = PointMaze(), PointMaze()
    reached = []

    def success(obs, reward, terminated, truncated, info):
        reached.append(terminated)
        return terminated

    with_gene = wrap(gene_maze, period=25, p=0.8, output="nearest-buffered")
    initial_only = GeneStartWrapper(
        plain_maze, get_state, set_state, success, valid=plain_maze.free,
        period=25, p=0.0, output="nearest-buffered",
    )
    solved_at = q_learning(with_gene, gene_maze, budget, seed)
    assert solved_at is not None, "GENE's starts did not make the maze solvable"
    assert with_gene.generator.stats.refits >= solved_at // 25 - 1
    assert q_learning(initial_only, plain_maze, budget, seed) is None
    # Nor did the initial-only run ever reach the goal while training.
    assert len(reached) == budget and not any(reached)
    # Its generator did run (refits on failed episodes only); it just never set a start.
    assert initial_only.generator.stats.refits == budget // 25


def test_the_maze_is_as_documented():
    # Breadth-first search over the maze's own dynamics: the shortest path is 42 moves, longer
    # than a 60-step random walk reaches (the initial-only run above never reached the goal).
    maze = PointMaze()
    maze.reset(seed=0)
    frontier, seen, depth = [maze.start], {maze.start}, 0
    while frontier and maze.goal not in {(round(x, 2), round(y, 2)) for x, y in frontier}:
        nxt = []
        for x, y in frontier:
            for a in range(4):
                maze.set_state(np.array((x, y), np.float32))
                obs, *_ = maze.step(a)
                s = (round(float(obs[0]), 2), round(float(obs[1]), 2))
                if s not in seen:
                    seen.add(s)
                    nxt.append(s)
        frontier, depth = nxt, depth + 1
    assert depth == 42
    assert len(seen) == 10 * 4 + 3  # four open rows and three one-cell gaps
