"""SARSA("KWTAPolicy", env) with no other arguments, beyond the paper's tasks (the defaults of
benchmarks/defaults.py)."""

import gymnasium as gym
import pytest
from stable_baselines3.common.envs import IdentityEnv
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_kwta import SARSA


def test_defaults_by_input_code():
    tabular = SARSA("KWTAPolicy", "FrozenLake-v1")
    assert (tabular.learning_rate, tabular.policy.net, tabular.policy.bias) == (0.3, "linear", False)
    paper = SARSA("KWTAPolicy", "sb3_kwta/PuddleWorld-v0")
    assert (paper.learning_rate, paper.policy.net, paper.policy.bias) == (0.005, "kwta", True)
    explicit = SARSA("KWTAPolicy", "FrozenLake-v1", learning_rate=0.05, policy_kwargs=dict(net="kwta"))
    assert (explicit.learning_rate, explicit.policy.net, explicit.policy.bias) == (0.05, "kwta", True)
    for net in ("kwta", "regular"):  # a hidden layer on a one-hot code: not the tabular step size
        hidden = SARSA("KWTAPolicy", "FrozenLake-v1", policy_kwargs=dict(net=net))
        assert (hidden.learning_rate, hidden.policy.net) == (0.005, net)
    linear = SARSA("KWTAPolicy", "sb3_kwta/PuddleWorld-v0", policy_kwargs=dict(net="linear"))
    assert linear.learning_rate == 0.005  # the Gaussian code keeps the paper's alpha for every network


@pytest.mark.parametrize("net", ["kwta", "regular"])
def test_a_hidden_layer_on_a_one_hot_code_does_not_diverge_with_the_default_step(net):
    # at the tabular 0.3 both diverge here within 40 steps (seed 0; the new-user trial of 2026-12-24)
    env = gym.make("CliffWalking-v1", max_episode_steps=200)
    SARSA("KWTAPolicy", env, seed=0, policy_kwargs=dict(net=net)).learn(5000)


def test_passes_sb3s_identity_test():
    # stable_baselines3/tests/test_identity.py: IdentityEnv(4), gamma 0.4, seed 1, reward threshold 90
    env = DummyVecEnv([lambda: IdentityEnv(4)])
    model = SARSA("KWTAPolicy", env, gamma=0.4, seed=1).learn(4000)
    evaluate_policy(model, env, n_eval_episodes=20, reward_threshold=90, warn=False)


@pytest.mark.parametrize(
    ("env_id", "steps", "threshold"),
    [("CliffWalking-v1", 20_000, -17.0), ("FrozenLake-v1", 50_000, 0.7)],
)
def test_learns_the_toy_text_tasks_with_no_arguments(env_id, steps, threshold):
    def make():
        return gym.make(env_id, max_episode_steps=200) if env_id == "CliffWalking-v1" else gym.make(env_id)

    model = SARSA("KWTAPolicy", make(), seed=0).learn(steps)
    eval_env = make()
    eval_env.reset(seed=10_000)
    mean, _ = evaluate_policy(model, eval_env, n_eval_episodes=100)
    assert mean >= threshold
