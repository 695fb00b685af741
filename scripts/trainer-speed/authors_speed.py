"""Times the authors' own trainers (IQN: train_IQN_model.py's IQNAgent; DQN: their vendored
SB3), one thread, evaluation off, with timers around their calls patched in from here.

    python authors_speed.py CHECKOUT iqn|dqn STEPS

CHECKOUT is a checkout of RobustFieldAutonomyLab/Distributional_RL_Navigation; nothing in it
is changed on disk. The agent, the environment, the curriculum and the hyperparameters are
theirs (train_IQN_model.py's and train_sb3_model.py's, seed 0); what this driver changes at
run time: IQNAgent.evaluation is a no-op (SB3: no eval_env, so no evaluation callback),
torch.set_num_threads(1), per-episode prints go to /dev/null. Prints one JSON line: steps/s
before learning starts and while learning, and the seconds of each phase in each stretch.
"""

import contextlib
import json
import os
import sys
import tempfile
import time

CHECKOUT, ALGO, STEPS = sys.argv[1], sys.argv[2], int(sys.argv[3])
os.chdir(CHECKOUT)
sys.path.insert(0, CHECKOUT)
sys.path.insert(0, os.path.join(CHECKOUT, "thirdparty"))

import torch  # noqa: E402

torch.set_num_threads(1)
torch.set_num_interop_threads(1)
import gym  # noqa: E402
import numpy as np  # noqa: E402
import marinenav_env.envs.marinenav_env  # noqa: E402,F401

LEARNING_STARTS = 10000
# train_IQN_model.py's and train_sb3_model.py's curriculum.
SCHEDULE = dict(
    timesteps=[0, 1000000, 2000000],
    num_cores=[4, 6, 8],
    num_obstacles=[6, 8, 10],
    min_start_goal_dis=[30.0, 35.0, 40.0],
)
PHASES = [
    "env", "act", "replay_push", "replay_sample", "target_forward", "online_forward",
    "loss", "backward", "clip", "optimizer", "target_copy",
]


class Clock:
    """Per-phase totals, split by stretch (0: before learning starts, 1: while learning)."""

    def __init__(self, stretch_of):
        self.stretch_of = stretch_of
        self.seconds = [{p: 0.0 for p in PHASES} for _ in range(2)]
        self.in_train = False

    def wrap(self, phase, fn, only_in_train=None):
        def timed(*args, **kwargs):
            if only_in_train is not None and self.in_train != only_in_train:
                return fn(*args, **kwargs)
            began = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[self.stretch_of()][phase] += time.perf_counter() - began
        return timed


def run_iqn():
    from thirdparty import IQNAgent

    env = gym.make("marinenav_env:marinenav_env-v0", seed=0, schedule=SCHEDULE)
    agent = IQNAgent(env.get_state_space_dimension(), env.get_action_space_dimension(), device="cpu", seed=100)
    agent.evaluation = lambda *a, **k: None
    clock = Clock(lambda: int(agent.current_timestep >= LEARNING_STARTS))
    boundary = {}

    env.step = clock.wrap("env", env.step)
    env.reset = clock.wrap("env", env.reset)
    act = clock.wrap("act", agent.act)

    def act_marking(state, eps, cvar=1.0):
        if agent.current_timestep == LEARNING_STARTS and "t" not in boundary:
            boundary["t"] = time.perf_counter()
            boundary["cpu"] = time.thread_time()
        return act(state, eps, cvar)

    agent.act = act_marking
    agent.memory.add = clock.wrap("replay_push", agent.memory.add)
    agent.memory.sample = clock.wrap("replay_sample", agent.memory.sample)
    local, target = agent.qnetwork_local, agent.qnetwork_target
    local.forward = clock.wrap("online_forward", local.forward, only_in_train=True)
    target.forward = clock.wrap("target_forward", target.forward)
    agent.optimizer.step = clock.wrap("optimizer", agent.optimizer.step)
    agent.optimizer.zero_grad = clock.wrap("optimizer", agent.optimizer.zero_grad)
    agent.soft_update = clock.wrap("target_copy", agent.soft_update)
    train = agent.train

    def train_timed(experiences):
        clock.in_train = True
        began = time.perf_counter()
        try:
            return train(experiences)
        finally:
            clock.in_train = False
            clock.seconds[1]["loss"] += time.perf_counter() - began

    agent.train = train_timed
    with patched_backward_and_clip(clock), tempfile.TemporaryDirectory() as log_dir:
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(null):
            began, began_cpu = time.perf_counter(), time.thread_time()
            agent.learn(total_timesteps=STEPS, train_env=env, eval_env=None, eval_config={},
                        eval_freq=10**12, eval_log_path=log_dir)
            ended, ended_cpu = time.perf_counter(), time.thread_time()
    # The loop runs STEPS + 1 environment steps (while current_timestep <= total).
    report(clock, (began, began_cpu), (boundary["t"], boundary["cpu"]), (ended, ended_cpu), LEARNING_STARTS, STEPS + 1 - LEARNING_STARTS,
           inside_update=["target_forward", "online_forward", "backward", "clip", "optimizer"])


@contextlib.contextmanager
def patched_backward_and_clip(clock):
    backward, clip = torch.Tensor.backward, torch.nn.utils.clip_grad_norm_
    torch.Tensor.backward = clock.wrap("backward", backward)
    torch.nn.utils.clip_grad_norm_ = clock.wrap("clip", clip)
    try:
        yield
    finally:
        torch.Tensor.backward, torch.nn.utils.clip_grad_norm_ = backward, clip


def run_dqn():
    from thirdparty import DQN
    import stable_baselines3.dqn.dqn as dqn_module

    env = gym.make("marinenav_env:marinenav_env-v0", seed=0, schedule=SCHEDULE)
    model = DQN(policy="ObsEncoderPolicy", env=env, learning_starts=LEARNING_STARTS, train_freq=1,
                verbose=1, seed=100, gamma=env.discount, device="cpu")
    clock = Clock(lambda: int(model.num_timesteps >= LEARNING_STARTS))
    boundary = {}
    inner = model.env.envs[0]
    inner.step = clock.wrap("env", inner.step)
    inner.reset = clock.wrap("env", inner.reset)
    sample_action = clock.wrap("act", model._sample_action)

    def sample_action_marking(*args, **kwargs):
        if model.num_timesteps == LEARNING_STARTS and "t" not in boundary:
            boundary["t"] = time.perf_counter()
            boundary["cpu"] = time.thread_time()
        return sample_action(*args, **kwargs)

    model._sample_action = sample_action_marking
    model.replay_buffer.add = clock.wrap("replay_push", model.replay_buffer.add)
    model.replay_buffer.sample = clock.wrap("replay_sample", model.replay_buffer.sample)
    model.q_net.forward = clock.wrap("online_forward", model.q_net.forward, only_in_train=True)
    model.q_net_target.forward = clock.wrap("target_forward", model.q_net_target.forward)
    opt = model.policy.optimizer
    opt.step = clock.wrap("optimizer", opt.step)
    opt.zero_grad = clock.wrap("optimizer", opt.zero_grad)
    dqn_module.polyak_update = clock.wrap("target_copy", dqn_module.polyak_update)
    train = model.train

    def train_timed(*args, **kwargs):
        clock.in_train = True
        began = time.perf_counter()
        try:
            return train(*args, **kwargs)
        finally:
            clock.in_train = False
            clock.seconds[1]["loss"] += time.perf_counter() - began

    model.train = train_timed
    with patched_backward_and_clip(clock):
        with open(os.devnull, "w") as null, contextlib.redirect_stdout(null):
            began, began_cpu = time.perf_counter(), time.thread_time()
            model.learn(total_timesteps=STEPS)
            ended, ended_cpu = time.perf_counter(), time.thread_time()
    report(clock, (began, began_cpu), (boundary["t"], boundary["cpu"]), (ended, ended_cpu), LEARNING_STARTS, STEPS - LEARNING_STARTS,
           inside_update=["replay_sample", "target_forward", "online_forward", "backward", "clip", "optimizer"])


def report(clock, began, boundary, ended, steps_before, steps_after, inside_update):
    """`inside_update`: the phases timed inside the update call (IQNAgent.train samples
    outside it, SB3's DQN.train inside)."""
    out = {"algo": ALGO, "steps": STEPS, "torch": torch.__version__, "numpy": np.__version__,
           "threads": torch.get_num_threads(), "stretches": []}
    stretches = [(steps_before, boundary[0] - began[0], boundary[1] - began[1]),
                 (steps_after, ended[0] - boundary[0], ended[1] - boundary[1])]
    for i, (steps, seconds, cpu) in enumerate(stretches):
        phases = dict(clock.seconds[i])
        # "loss" was timed around the whole update: what the phases inside it leave is the
        # loss arithmetic and the update's own Python.
        phases["loss"] = max(phases["loss"] - sum(phases[p] for p in inside_update), 0.0)
        phases["other"] = max(seconds - sum(phases.values()), 0.0)
        out["stretches"].append({"name": ["before_learning", "while_learning"][i], "steps": steps,
                                 "seconds": seconds, "steps_per_s": steps / seconds,
                                 "cpu_seconds": cpu, "cpu_steps_per_s": steps / cpu, "phases": phases})
    print(json.dumps(out))


if __name__ == "__main__":
    {"iqn": run_iqn, "dqn": run_dqn}[ALGO]()
