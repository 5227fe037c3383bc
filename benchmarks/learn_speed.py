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

from benchmarks.runner.paths import ROOT
from benchmarks.runner.provenance import provenance_markdown, write_report
from benchmarks.train_overhead import time_learn
from sb3_adherence import AdherenceDQN
from sb3_adherence.envs.lane_change.vector import make_sb3_vec_env
from sb3_adherence.zoo_config import read_zoo_hyperparameters

ENV_ID = "LaneChange-v0"
TUNED_ZOO_FILE = os.path.join(ROOT, "zoo_configs", "tuned", "adherence_dqn.yml")
#: The Adam variants ``--optimizer-kwargs`` can name (torch's own options; "default" is its for-loop Adam on CPU).
OPTIMIZER_VARIANTS: dict[str, dict[str, Any]] = {"default": {}, "foreach": {"foreach": True}, "fused": {"fused": True}}


def tuned_kwargs() -> tuple[dict[str, Any], dict[str, Any]]:
    """The tuned zoo file's AdherenceDQN kwargs and env kwargs."""
    kwargs, env_kwargs, _ = read_zoo_hyperparameters(TUNED_ZOO_FILE, ENV_ID, AdherenceDQN)
    return kwargs, env_kwargs


def bare_step(kwargs: dict[str, Any], optimizer_kwargs: dict[str, Any], seed: int = 0) -> Callable[[int], None]:
    """``run(n)``: n bare DQN gradient steps (+ one single-observation forward each) with the zoo file's settings.

    :param kwargs: the zoo file's algorithm kwargs (network, batch size, learning rate, gamma, clipping)
    :param optimizer_kwargs: extra kwargs of Adam
    :param seed: of the network and the data
    """
    th.manual_seed(seed)
    obs_dim = gym.make(ENV_ID).observation_space.shape[0]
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

    def run(n_steps: int) -> None:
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


def main() -> None:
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
    args = parser.parse_args()
    th.set_num_threads(1)
    load_at_start = os.getloadavg()[0]
    kwargs, env_kwargs = tuned_kwargs()

    variants = ["default", *[name for name in args.optimizer_kwargs if name != "default"]]
    timed: dict[str, Callable[[int], None]] = {}
    for name in variants:
        timed[f"bare step, {name} Adam"] = bare_step(kwargs, OPTIMIZER_VARIANTS[name])
    for n_envs in [1, *args.n_envs]:
        for name in variants:
            model = learner(kwargs, env_kwargs, n_envs, OPTIMIZER_VARIANTS[name], args.warm_up)
            label = f"AdherenceDQN.learn, {'one env' if n_envs == 1 else f'{n_envs} envs'}, {name} Adam"
            timed[label] = lambda n_steps, model=model: model.learn(n_steps, reset_num_timesteps=False)
    for run in timed.values():  # warm-up (first-call costs)
        run(args.block // 10)
    seconds: dict[str, list[float]] = {label: [] for label in timed}
    labels = list(timed)
    for round_index in range(args.rounds):
        shift = round_index % len(labels)
        for label in labels[shift:] + labels[:shift]:
            start = time.process_time()
            timed[label](args.block)
            seconds[label].append((time.process_time() - start) / args.block)
    rates = {label: 1.0 / float(np.median(values)) for label, values in seconds.items()}
    limit = rates["bare step, default Adam"]
    # The Adam variant of each row (the last word but one of its label), for the ratio to the same variant's step.
    same_adam_limits = {label: rates[f"bare step, {label.split()[-2]} Adam"] for label in rates}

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
        "| measured | steps/s | ratio to the bare step (default Adam) | ratio to the bare step (same Adam) |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {label} | {rate:.0f} | {rate / limit:.3f} | {rate / same_adam_limits[label]:.3f} |"
        for label, rate in rates.items()
    ]
    lines += [
        "",
        "Only `one env, default Adam` has the numerics of the committed runs; the vector env collects in another "
        "order and foreach/fused Adam rounds differently (opt-in options, see docs/performance.md).",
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
    if args.output:
        write_report(args.output, report)
    else:
        print(report)


if __name__ == "__main__":
    main()
