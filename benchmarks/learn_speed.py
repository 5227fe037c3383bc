"""AdherenceDQN.learn against the machine's limit, a bare DQN gradient step, measured in the same run (issue 25).

The limit: DQN's gradient step on tensors already in memory (the target network's forward on the next
observations, the online forward, the Huber loss, backward, gradient clipping, Adam) plus one forward on one
observation (choosing the action), with the tuned zoo file's network, batch size, learning rate and clipping.
Anything ``learn()`` spends beyond that per transition (the env, the human, replay sampling, the target's extra
terms, SB3's bookkeeping) is overhead; target: ``AdherenceDQN.learn`` at >= 0.8 of the limit's rate.

Measured, in alternating rounds so that machine noise hits all alike, by the CPU time of this single-threaded
process (one torch thread):

- the bare step, with torch's default Adam and with each ``--optimizer-kwargs`` variant;
- ``AdherenceDQN.learn`` with the tuned zoo file on LaneChange-v0: one env (the default settings, the numerics
  of the committed runs), and with ``--n-envs N`` the native vector env (``make_sb3_vec_env``) with one gradient
  step per collected transition (``gradient_steps=-1``: N per vector step; this collects in another order, so
  other numbers than one env), and each ``--optimizer-kwargs`` variant (``policy_kwargs["optimizer_kwargs"]``);
- the benchmarks' runner's own training path (:func:`benchmarks.runner.models.build_model`, then ``learn``) on
  LaneChangeSituations-v0 with ``zoo_configs/situations_fast/`` (8 envs of the native vector env, one gradient step
  per transition, fused Adam; also with torch's default Adam) and, for reference, ``zoo_configs/situations/`` (one
  env, the numerics of the committed runs), against the bare step on that env's observation, with each Adam;
- on a fast toy (``benchmarks.train_overhead``'s finite MDP behind ``HumanComplianceWrapper``, SB3's default
  ``train_freq=4``, batch 64): ``AdherenceDQN.learn`` against ``DQN.learn`` (target: ratio <= 1.10).

    python -m benchmarks.learn_speed [--rounds 9] [--block 1000] [--n-envs 8] [--optimizer-kwargs fused]
    python -m benchmarks.learn_speed --output benchmarks/results/learn_speed.md   # the committed figures

The report is printed; it is written to a file only with ``--output``.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.torch_layers import create_mlp
from torch.nn import functional as F

from benchmarks.runner.models import algorithm_kwargs, build_model, zoo_file
from benchmarks.runner.paths import ROOT
from benchmarks.runner.provenance import provenance_markdown, write_report
from benchmarks.runner.specs import METHODS, PAPER_THETA, Budget, RunSpec
from benchmarks.train_overhead import time_learn
from sb3_adherence import AdherenceDQN
from sb3_adherence.envs.lane_change.vector import make_sb3_vec_env
from sb3_adherence.zoo_config import read_zoo_hyperparameters, read_zoo_n_envs

ENV_ID = "LaneChange-v0"
TUNED_ZOO_FILE = os.path.join(ROOT, "zoo_configs", "tuned", "adherence_dqn.yml")
SITUATIONS_ENV_ID = "LaneChangeSituations-v0"
#: The runner's fast set (native vector env, fused Adam) and the one-env set it derives from.
FAST_ZOO_SET, ONE_ENV_ZOO_SET = "situations_fast", "situations"
#: The Adam variants ``--optimizer-kwargs`` can name (torch's own options; "default" is its for-loop Adam on CPU).
OPTIMIZER_VARIANTS: dict[str, dict[str, Any]] = {"default": {}, "foreach": {"foreach": True}, "fused": {"fused": True}}


def tuned_kwargs() -> tuple[dict[str, Any], dict[str, Any]]:
    """The tuned zoo file's AdherenceDQN kwargs and env kwargs."""
    kwargs, env_kwargs, _ = read_zoo_hyperparameters(TUNED_ZOO_FILE, ENV_ID, AdherenceDQN)
    return kwargs, env_kwargs


def bare_step(
    kwargs: dict[str, Any], optimizer_kwargs: dict[str, Any], obs_dim: int, seed: int = 0
) -> Callable[[int], int]:
    """``run(n)``: n bare DQN gradient steps (+ one single-observation forward each) with the zoo file's settings.

    :param kwargs: the zoo file's algorithm kwargs (network, batch size, learning rate, gamma, clipping; its own
        ``optimizer_kwargs`` are not used)
    :param optimizer_kwargs: extra kwargs of Adam
    :param obs_dim: the size of the env's observation
    :param seed: of the network and the data
    :return: ``run``, which returns the number of steps done
    """
    th.manual_seed(seed)
    n_actions, batch_size = 3, kwargs["batch_size"]
    policy_kwargs = kwargs.get("policy_kwargs", {})
    layers = create_mlp(obs_dim, n_actions, policy_kwargs.get("net_arch", [64, 64]),
                        policy_kwargs.get("activation_fn", th.nn.ReLU))
    q_net = th.nn.Sequential(*layers)
    q_net_target = copy.deepcopy(q_net)
    optimizer = th.optim.Adam(q_net.parameters(), lr=kwargs["learning_rate"], **optimizer_kwargs)
    observations, next_observations = th.rand(2, batch_size, obs_dim)
    actions = th.randint(n_actions, (batch_size, 1))
    rewards, dones = th.rand(batch_size, 1), (th.rand(batch_size, 1) < 0.03).float()
    observation = th.rand(1, obs_dim)
    gamma, max_grad_norm = kwargs.get("gamma", 0.99), kwargs.get("max_grad_norm", 10.0)

    def run(n_steps: int) -> int:
        for _ in range(n_steps):
            with th.no_grad():
                next_q_values = q_net_target(next_observations).max(dim=1, keepdim=True)[0]
                target_q_values = rewards + (1 - dones) * gamma * next_q_values
            current_q_values = th.gather(q_net(observations), dim=1, index=actions)
            loss = F.smooth_l1_loss(current_q_values, target_q_values)
            optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(q_net.parameters(), max_grad_norm)
            optimizer.step()
            loss.item()
            with th.no_grad():
                q_net(observation).argmax(dim=1)
        return n_steps

    return run


def timed_learn(model: Any) -> Callable[[int], int]:
    """``run(n)``: ``model.learn(n)`` continuing its training; it returns the transitions collected.

    On N envs ``learn`` stops at the first vector step that reaches n.
    """

    def run(n_steps: int) -> int:
        before = model.num_timesteps
        model.learn(n_steps, reset_num_timesteps=False)
        return model.num_timesteps - before

    return run


def learner(kwargs: dict[str, Any], env_kwargs: dict[str, Any], n_envs: int, optimizer_kwargs: dict[str, Any],
            warm_up: int, seed: int = 0) -> AdherenceDQN:
    """AdherenceDQN with the zoo file's settings, warmed up past ``learning_starts``.

    :param kwargs: the zoo file's algorithm kwargs
    :param env_kwargs: the zoo file's env kwargs
    :param n_envs: 1: one env (``gym.make``); more: the native vector env, one gradient step per transition
    :param optimizer_kwargs: extra kwargs of Adam (``policy_kwargs["optimizer_kwargs"]``)
    :param warm_up: env steps of the warm-up beyond ``learning_starts``
    :param seed: of the model and the envs
    """
    kwargs = copy.deepcopy(kwargs)
    if optimizer_kwargs:
        kwargs["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}), "optimizer_kwargs": optimizer_kwargs}
    if n_envs == 1:
        env = gym.make(ENV_ID, **env_kwargs)
    else:
        env = make_sb3_vec_env(n_envs, seed=seed, **env_kwargs)
        kwargs["gradient_steps"] = -1  # as many gradient steps as transitions collected: n_envs per vector step
    model = AdherenceDQN("MlpPolicy", env, seed=seed, device="cpu", **kwargs)
    model.learn(kwargs.get("learning_starts", 100) + warm_up)
    return model


def runner_spec(zoo_set: str) -> RunSpec:
    """A runner spec of AdherenceDQN (estimated theta) on LaneChangeSituations-v0 with ``zoo_configs/<zoo_set>/``."""
    budget = Budget(zoo_set, None, 1, 1, env_id=SITUATIONS_ENV_ID)
    return RunSpec("learn_speed", "adherence_dqn", PAPER_THETA, 0, budget, METHODS["adherence_dqn"])


def runner_learner(zoo_set: str, optimizer_kwargs: dict[str, Any], warm_up: int) -> AdherenceDQN:
    """The runner's model of :func:`runner_spec`, warmed up past ``learning_starts``.

    Built by :func:`~benchmarks.runner.models.build_model`, with Adam's ``optimizer_kwargs`` in place of the zoo
    file's.

    :param zoo_set: the zoo set
    :param optimizer_kwargs: extra kwargs of Adam (``policy_kwargs["optimizer_kwargs"]``)
    :param warm_up: transitions of the warm-up beyond ``learning_starts``
    """
    spec = runner_spec(zoo_set)
    kwargs, _, _ = algorithm_kwargs(spec)
    policy_kwargs = {**kwargs.get("policy_kwargs", {}), "optimizer_kwargs": optimizer_kwargs}
    model, _, _ = build_model(spec, policy_kwargs=policy_kwargs)
    model.learn(kwargs.get("learning_starts", 100) + warm_up)
    return model


def table_lines(rates: dict[str, float], limit_label: str) -> list[str]:
    """Markdown rows of ``rates``: steps/s, the ratio to ``limit_label``'s rate and to the bare step of the same Adam.

    The Adam variant of a row is the last word but one of its label; the bare steps of the table are labelled
    ``limit_label`` with that word replaced.
    """
    limit_words = limit_label.split()
    lines = [
        "| measured | steps/s | ratio to the bare step (default Adam) | ratio to the bare step (same Adam) |",
        "|---|---|---|---|",
    ]
    for label, rate in rates.items():
        same_adam = rates[" ".join([*limit_words[:-2], label.split()[-2], limit_words[-1]])]
        lines.append(f"| {label} | {rate:.0f} | {rate / rates[limit_label]:.3f} | {rate / same_adam:.3f} |")
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=9, help="alternating rounds")
    parser.add_argument("--block", type=int, default=1000, help="steps (transitions) per timed block")
    parser.add_argument("--n-envs", type=int, nargs="*", default=[8], help="vector env sizes to measure too")
    parser.add_argument("--optimizer-kwargs", nargs="*", default=["fused"], choices=sorted(OPTIMIZER_VARIANTS),
                        help="Adam variants measured besides the default (bare step and one-env learn)")
    parser.add_argument("--warm-up", type=int, default=500, help="learn() steps past learning_starts before timing")
    parser.add_argument("--toy-rounds", type=int, default=15)
    parser.add_argument("--toy-block", type=int, default=2000, help="env steps per timed toy learn() block")
    parser.add_argument("--toy-learning-starts", type=int, default=1000)
    parser.add_argument("--output", help="write the report there (e.g. benchmarks/results/learn_speed.md)")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    load_at_start = os.getloadavg()[0]
    kwargs, env_kwargs = tuned_kwargs()

    variants = ["default", *[name for name in args.optimizer_kwargs if name != "default"]]
    # Two tables, each with its own bare steps: LaneChange-v0 with the tuned zoo file, and the runner's path on
    # LaneChangeSituations-v0 (another observation size); timed together in the same alternating rounds.
    tuned: dict[str, Callable[[int], int]] = {}
    obs_dim = gym.make(ENV_ID).observation_space.shape[0]
    for name in variants:
        tuned[f"bare step, {name} Adam"] = bare_step(kwargs, OPTIMIZER_VARIANTS[name], obs_dim)
    for n_envs in [1, *args.n_envs]:
        for name in variants:
            model = learner(kwargs, env_kwargs, n_envs, OPTIMIZER_VARIANTS[name], args.warm_up)
            tuned[f"AdherenceDQN.learn, {'one env' if n_envs == 1 else f'{n_envs} envs'}, {name} Adam"] = (
                timed_learn(model)
            )
    runner: dict[str, Callable[[int], int]] = {}
    fast_kwargs, _, _ = algorithm_kwargs(runner_spec(FAST_ZOO_SET))
    fast_n_envs = read_zoo_n_envs(zoo_file(FAST_ZOO_SET, "adherence_dqn"), SITUATIONS_ENV_ID)
    one_env = runner_learner(ONE_ENV_ZOO_SET, {}, args.warm_up)
    for name in variants:
        runner[f"bare step (situations observation), {name} Adam"] = bare_step(
            fast_kwargs, OPTIMIZER_VARIANTS[name], one_env.observation_space.shape[0]
        )
    runner[f"runner, {ONE_ENV_ZOO_SET} (one env), default Adam"] = timed_learn(one_env)
    for name in variants:
        model = runner_learner(FAST_ZOO_SET, OPTIMIZER_VARIANTS[name], args.warm_up)
        runner[f"runner, {FAST_ZOO_SET} ({fast_n_envs} envs), {name} Adam"] = timed_learn(model)
    timed = {**tuned, **runner}
    for run in timed.values():  # warm-up (first-call costs)
        run(args.block // 10)
    seconds: dict[str, list[float]] = {label: [] for label in timed}
    labels = list(timed)
    for round_index in range(args.rounds):
        shift = round_index % len(labels)
        for label in labels[shift:] + labels[:shift]:
            start = time.process_time()
            n_steps = timed[label](args.block)
            seconds[label].append((time.process_time() - start) / n_steps)
    rates = {label: 1.0 / float(np.median(values)) for label, values in seconds.items()}

    toy_medians, toy_ratio, toy_quartiles = time_learn(
        args.toy_rounds, args.toy_block, [64, 64], args.toy_learning_starts, batch_size=64
    )

    lines = [
        "# AdherenceDQN.learn against the machine's limit (a bare DQN gradient step)",
        "",
        provenance_markdown(),
        f"1-minute load average: {load_at_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end "
        f"({os.cpu_count()} cores). One torch thread; CPU time of this process.",
        "",
        f"## LaneChange-v0, tuned zoo file (`zoo_configs/tuned/adherence_dqn.yml`: batch {kwargs['batch_size']}, "
        f"MLP {kwargs.get('policy_kwargs', {}).get('net_arch')}, train_freq {kwargs.get('train_freq')})",
        "",
        f"{args.rounds} rounds of {args.block} steps each (the order rotated every round); median rates. A learn() "
        "step is one transition and one gradient step (on N envs: a vector step of N transitions and N gradient "
        "steps, `gradient_steps=-1`); a bare step is one gradient step and one forward.",
        "",
        *table_lines({label: rates[label] for label in tuned}, "bare step, default Adam"),
        "",
        "Only `one env, default Adam` has the numerics of the committed runs; the vector env collects in another "
        "order and foreach/fused Adam rounds differently (opt-in options, see docs/performance.md).",
        "",
        f"## LaneChangeSituations-v0 through the benchmarks' runner (`zoo_configs/{FAST_ZOO_SET}/`)",
        "",
        "The runner's own training path (`build_model` of a spec, then `learn`) of AdherenceDQN (estimated theta): "
        f"`zoo_configs/{FAST_ZOO_SET}/adherence_dqn.yml` (n_envs {fast_n_envs}: the native vector env, "
        f"gradient_steps {fast_kwargs['gradient_steps']}, one gradient step per transition; the file's Adam is "
        "fused, the default-Adam row replaces it), and for reference "
        f"`zoo_configs/{ONE_ENV_ZOO_SET}/adherence_dqn.yml` (one env, default Adam: the numerics of the committed "
        "runs). The bare steps have these files' settings on this env's observation "
        f"({one_env.observation_space.shape[0]} values). Timed in the same rounds as the table above.",
        "",
        *table_lines({label: rates[label] for label in runner}, "bare step (situations observation), default Adam"),
        "",
        "## A fast toy: AdherenceDQN.learn against DQN.learn",
        "",
        "`benchmarks.train_overhead`'s finite MDP (20 states, 3 actions) behind HumanComplianceWrapper, the same "
        f"for both; SB3's default DQN settings (train_freq 4, MLP [64, 64]) with batch 64, learning_starts "
        f"{args.toy_learning_starts}; {args.toy_rounds} alternating rounds of learn({args.toy_block}, "
        "reset_num_timesteps=False); medians of CPU time.",
        "",
        "| AdherenceDQN (ms/step) | DQN (ms/step) | ratio | quartiles of the rounds' ratios |",
        "|---|---|---|---|",
        f"| {toy_medians['AdherenceDQN'] * 1e3:.3f} | {toy_medians['DQN'] * 1e3:.3f} | {toy_ratio:.3f} | "
        f"{toy_quartiles[0]:.3f} - {toy_quartiles[1]:.3f} |",
    ]
    report = "\n".join(lines) + "\n"
    write_report(args.output, report)


if __name__ == "__main__":
    main()
