"""The studies as data: the agents, the budgets (tasks x agents x seeds, rounds) and one run's spec.

:func:`sb3_kwta.paper.runner.run_study` reads a :class:`Budget` and runs its :func:`plan`; nothing
here trains or imports a runner. :data:`BUDGETS` holds every budget ``sb3-kwta reproduce
--budget`` knows: the paper's (``tiny``, ``quick``, ``main``, ``medium``, ``full``) and the
control study's (:data:`CONTROL_BUDGET`, see :mod:`sb3_kwta.paper.control`).
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from sb3_kwta.paper.callbacks import mountain_car_test_starts

#: agent name -> (algo, net)
AGENTS: dict[str, tuple[str, str]] = {
    "sarsa-linear": ("sarsa", "linear"),
    "sarsa-regular": ("sarsa", "regular"),
    "sarsa-kwta": ("sarsa", "kwta"),
    "dqn-mlp": ("dqn", "mlp"),
    "dqn-kwta": ("dqn", "kwta"),
    # the authors' code's settings (AUTHORS_VARIANT) and DQN at 5e5 steps
    "sarsa-regular-authors": ("sarsa", "regular"),
    "sarsa-kwta-authors": ("sarsa", "kwta"),
    "dqn-mlp-5e5": ("dqn", "mlp"),
    "dqn-kwta-5e5": ("dqn", "kwta"),
}
SARSA_AGENTS = ("sarsa-linear", "sarsa-regular", "sarsa-kwta")

#: The main job runs with the compiled kernels' strict arithmetic (``KWTAPolicy(strict_arithmetic=True)``):
#: the same floats on any x86-64 CPU, so its committed results can be checked anywhere (tests/test_drift.py).
STRICT = {"policy_kwargs": "dict(strict_arithmetic=True)"}


@dataclass
class TaskBudget:
    """How much of one task to run: ``n_episodes`` (SARSA's; None means the paper's cap and
    stopping rule); ``dqn_timesteps`` None means the zoo's n_timesteps (DQN's budget is always
    in steps)."""

    agents: tuple[str, ...]
    seeds: int
    n_episodes: int | None = None
    dqn_timesteps: int | None = None
    eval_every: int | None = -1
    n_test_episodes: int | None = None
    hyperparams: dict[str, Any] = field(default_factory=dict)
    #: per agent: hyperparameter overrides, seeds, DQN timesteps (the control study's variants)
    agent_hyperparams: dict[str, dict[str, Any]] = field(default_factory=dict)
    agent_seeds: dict[str, int] = field(default_factory=dict)
    agent_timesteps: dict[str, int] = field(default_factory=dict)
    #: SARSA: a resumable checkpoint every this many steps (run_study resumes from it)
    checkpoint_every: int | None = None
    #: DQN's (with its replay buffer; at the next rollout start after this many steps)
    dqn_checkpoint_every: int | None = None
    #: a "test" entry of the run's config (fixed-start greedy tests, see train_run)
    test: dict[str, Any] | None = None


@dataclass
class Budget:
    name: str
    description: str
    tasks: dict[str, TaskBudget]
    #: staged order ``[(task, agents, episodes), ...]``: every unfinished run of ``agents`` on
    #: ``task`` is trained to ``episodes`` (None: to its end); workers take the stages in this
    #: order, a run's next stage once its previous one is done (see :func:`sb3_kwta.paper.runner.run_stages`)
    rounds: list[tuple[str, tuple[str, ...], int | None]] | None = None
    #: the report ``sb3-kwta reproduce`` writes: ``"study"`` (:func:`sb3_kwta.paper.study.summarize`)
    #: or ``"control"`` (:func:`sb3_kwta.paper.control.report`, from the runs' test logs)
    report: str = "study"


_PAPER_BUDGETS: dict[str, Budget] = {
    "tiny": Budget(
        "tiny",
        "smoke test: seconds",
        {"puddle_world": TaskBudget(("sarsa-linear", "sarsa-kwta"), seeds=2, n_episodes=5)},
    ),
    "main": Budget(
        "main",
        "the paper's puddle-world protocol: SARSA Linear/Regular/kWTA with the paper's settings, 20 seeds x "
        "6000 episodes (the paper: 20 runs of up to 44,100 episodes with its stopping rule), strict arithmetic: "
        "a few minutes on 2 cores",
        {"puddle_world": TaskBudget(SARSA_AGENTS, seeds=20, n_episodes=6000, hyperparams=STRICT)},
    ),
    "quick": Budget(
        "quick",
        "puddle world, SARSA Linear/Regular/kWTA, 3 seeds x 2000 episodes (paper: 20 x up to 44,100): "
        "about a minute on 2 cores",
        {"puddle_world": TaskBudget(SARSA_AGENTS, seeds=3, n_episodes=2000, hyperparams=STRICT)},
    ),
    "medium": Budget(
        "medium",
        "puddle world, all five agents, 5 seeds x 6000 episodes (DQN 1e5 steps); mountain car and acrobot, "
        "SARSA networks, 2 seeds x 300 episodes with a test every 100: about 1.5-2 hours on 2 cores",
        {
            "puddle_world": TaskBudget(tuple(AGENTS), seeds=5, n_episodes=6000, dqn_timesteps=100_000),
            "mountain_car": TaskBudget(SARSA_AGENTS, seeds=2, n_episodes=300, eval_every=100, n_test_episodes=5),
            "acrobot": TaskBudget(SARSA_AGENTS, seeds=2, n_episodes=300, eval_every=100),
        },
    ),
    "full": Budget(
        "full",
        "the paper's study: 3 tasks x 5 agents x 20 seeds, the paper's caps (44,100 / 200,000 / 200,000 "
        "episodes) and stopping rules, DQN at the zoo's n_timesteps. At the measured SARSA-kWTA speeds "
        "(benchmarks/README.md: ~14,000 / 3,500 / 1,500 steps/s per core) a puddle-world run takes at most "
        "~5 min, a mountain-car or acrobot run that reaches the 200,000-episode cap hours to days: "
        "days to weeks on 2 cores",
        {
            "puddle_world": TaskBudget(tuple(AGENTS), seeds=20),
            "mountain_car": TaskBudget(tuple(AGENTS), seeds=20),
            "acrobot": TaskBudget(tuple(AGENTS), seeds=20),
        },
    ),
}


@dataclass(frozen=True)
class RunSpec:
    task: str
    agent: str
    seed: int
    n_episodes: int | None
    n_timesteps: int | None
    eval_every: int | None
    n_test_episodes: int | None
    hyperparams: tuple[tuple[str, Any], ...] = ()
    checkpoint_every: int | None = None
    test: str | None = None  #: JSON of the config's "test" entry

    @property
    def algo(self) -> str:
        return AGENTS[self.agent][0]

    @property
    def net(self) -> str:
        return AGENTS[self.agent][1]

    def folder(self, out: Path) -> Path:
        return Path(out) / "runs" / self.task / self.agent / f"seed{self.seed}"

    # what :func:`sb3_kwta.paper.runner.run_one` asks of a run (an ablation run answers the same)
    #: the scores of a run whose network diverged (it reached no goal)
    failed_scores = {"success_rate": 0.0, "test_success_rate": 0.0}

    def config(self) -> dict[str, Any]:
        """The run's resolved config (``config.yml``)."""
        from sb3_kwta.paper.run_config import resolve_config

        config = resolve_config(
            self.algo,
            self.task,
            self.net,
            seed=self.seed,
            hyperparams=dict(self.hyperparams),
            n_episodes=self.n_episodes,
            n_timesteps=self.n_timesteps,
            eval_every=self.eval_every,
            n_test_episodes=self.n_test_episodes,
        )
        if self.test is not None:
            config["test"] = json.loads(self.test)
        return config

    def train_options(self, stop_at_episodes: int | None) -> dict[str, Any]:
        """:func:`~sb3_kwta.paper.experiment.train_run`'s options: resumable where it checkpoints."""
        return {
            "checkpoint_every": self.checkpoint_every,
            "resume": self.checkpoint_every is not None,
            "stop_at_episodes": stop_at_episodes,
        }

    def record(self) -> dict[str, Any]:
        """The run's identity, the first fields of its ``result.json``."""
        record: dict[str, Any] = {**asdict(self), "algo": self.algo, "net": self.net}
        record.pop("hyperparams")
        record.pop("test")
        return record

    def score(self, folder: Path, config: dict[str, Any], out: Path) -> dict[str, Any]:
        from sb3_kwta.paper.scoring import evaluate_run

        return evaluate_run(folder, config)


def seed_folders(agent_dir: str | Path) -> list[Path]:
    """The ``seed<n>`` run folders of one agent, by n (anything else there, e.g. a
    ``seed0.bak`` copy, is not a run)."""
    folders = [p for p in Path(agent_dir).glob("seed*") if p.is_dir() and re.fullmatch(r"seed\d+", p.name)]
    return sorted(folders, key=lambda p: int(p.name[4:]))


def plan(
    budget: Budget,
    seeds: int | None = None,
    tasks: list[str] | None = None,
    agents: list[str] | None = None,
    engine: str | None = None,
) -> list[RunSpec]:
    """Every run of a budget (optionally fewer seeds, a subset of tasks or agents; ``engine``
    sets SARSA's ``engine`` argument, see :class:`sb3_kwta.SARSA`)."""
    specs = []
    for task, tb in budget.tasks.items():
        if tasks and task not in tasks:
            continue
        for agent in tb.agents:
            if agents and agent not in agents:
                continue
            is_dqn = AGENTS[agent][0] == "dqn"
            hyperparams = {**tb.hyperparams, **tb.agent_hyperparams.get(agent, {})}
            if engine is not None and not is_dqn:
                hyperparams["engine"] = engine
            dqn_timesteps = tb.agent_timesteps.get(agent, tb.dqn_timesteps)
            n_seeds = min(seeds, tb.agent_seeds.get(agent, seeds)) if seeds else tb.agent_seeds.get(agent, tb.seeds)
            for seed in range(n_seeds):
                specs.append(
                    RunSpec(
                        task=task,
                        agent=agent,
                        seed=seed,
                        # DQN's budget is in steps: the given ones, else the zoo's n_timesteps of
                        # hyperparams/dqn.yml (an episode cap would turn into n_episodes x T steps)
                        n_episodes=None if is_dqn else tb.n_episodes,
                        n_timesteps=dqn_timesteps if is_dqn else None,
                        eval_every=tb.eval_every,
                        n_test_episodes=tb.n_test_episodes,
                        hyperparams=tuple(sorted(hyperparams.items())),
                        checkpoint_every=tb.dqn_checkpoint_every if is_dqn else tb.checkpoint_every,
                        test=None if tb.test is None else json.dumps(tb.test),
                    )
                )
    return specs


# ------------------------------------------------------------ the control study
AUTHORS_AGENTS = ("sarsa-regular-authors", "sarsa-kwta-authors")
DQN_ZOO = ("dqn-mlp", "dqn-kwta")
DQN_LONG = ("dqn-mlp-5e5", "dqn-kwta-5e5")

#: The authors' code (root-master/td-sparse at a70aebe; NOTES.md "The authors' code, read line by
#: line") where it differs from the paper's text: no hidden/output biases, the carried loop
#: (q(s', .) from the pass before the update), the adaptive epsilon and alpha rules; mountain car on
#: [-1.5, 0.6] with grid starts and 2605 hidden units; acrobot's book dynamics and 16,800 hidden units.
AUTHORS_VARIANT: dict[str, dict[str, Any]] = {
    "mountain_car": {
        "policy_kwargs": "dict(n_hidden=2605, bias=False)",
        "carry_forward": True,
        "env_kwargs": "dict(min_position=-1.5, max_position=0.6, start='grid')",
        "callback": [
            {"sb3_kwta.paper.callbacks.AuthorsAdaptiveRates": {}},
            {"sb3_kwta.callbacks.StopOnConvergence": {"td_threshold": 0.05}},
        ],
    },
    "acrobot": {
        "policy_kwargs": "dict(n_hidden=16800, bias=False)",
        "carry_forward": True,
        "env_kwargs": "dict(dynamics='book')",
        "callback": [
            {
                "sb3_kwta.paper.callbacks.AuthorsAdaptiveRates": {
                    "epsilon_bounds": [1e-4, 0.05],
                    "epsilon_success": 0.99,
                    "epsilon_failure": 1.01,
                    "alpha_bounds": [1e-5, 1e-4],
                    "alpha_success": 0.99,
                    "alpha_failure": 1.01,
                }
            },
            {"sb3_kwta.callbacks.StopOnConvergence": {"td_threshold": 0.05}},
        ],
    },
}

#: DQN's budget is in steps: it is tested every ``every_steps`` environment steps instead.
MOUNTAIN_CAR_TEST = {"starts": mountain_car_test_starts().tolist(), "grid_size": 41, "every_steps": 10_000}
ACROBOT_TEST = {"starts": [[0.0, 0.0, 0.0, 0.0]], "grid_size": 0, "every_steps": 10_000}
#: Issue 25: interference and shared winners on a fixed probe grid
#: (:func:`~sb3_kwta.paper.representation.interference_probe`) at these training episodes, in
#: SARSA runs, during the test phase (``interference.csv``). Acrobot's seeds from 5 on have it
#: (seeds 0-4 were trained before it existed); a run folder's config says whether it has.
#: Mountain car's SARSA runs were retrained with it (21 x 21 states, puddle world's grid, also at
#: their last episode) into ``results/control/probes``: the probe restores the weights and draws no
#: random number, but on another CPU the default fastmath floats differ from the first episodes
#: on, so those runs are a second sample of the protocol, not replays of the committed ones.
PROBE_EPISODES = [500, 1000, 1500, 3000, 5000]
ACROBOT_PROBED_TEST = {**ACROBOT_TEST, "interference": {"episodes": PROBE_EPISODES, "points": 4}}
MOUNTAIN_CAR_PROBED_TEST = {
    **MOUNTAIN_CAR_TEST,
    "interference": {"episodes": [*PROBE_EPISODES, 10_000], "points": 21},
}

CONTROL_AGENTS = (*SARSA_AGENTS, *AUTHORS_AGENTS, *DQN_ZOO, *DQN_LONG)
#: Acrobot leaves out DQN-kWTA at 5e5 steps: 35 CPU ms per env step while it learns (8400 hidden
#: units, a gradient step of batch 128 per env step), 4.8 CPU hours per seed, 14 for 3 seeds
#: (benchmarks/kwta_selection.py; the 1e5-step runs then took 0.79-0.86 h, so about 12 for 3);
#: its 5 seeds at the zoo's 1e5 steps stay.
ACROBOT_AGENTS = tuple(a for a in CONTROL_AGENTS if a != "dqn-kwta-5e5")
CONTROL_SARSA_AGENTS = (*SARSA_AGENTS, *AUTHORS_AGENTS)

CONTROL_BUDGET = Budget(
    "control",
    "mountain car: SARSA Linear/Regular/kWTA 5 seeds x 10,000 episodes (or the paper's stopping rule), the authors' "
    "settings for Regular/kWTA 3 seeds, DQN MlpPolicy/kWTA 5 seeds x 1.2e5 steps and 10 seeds x 5e5; acrobot: the "
    "same nets x 5,000 episodes (2.5 % of the paper's cap), DQN MlpPolicy/kWTA 5 x 1e5, MlpPolicy 3 x 5e5; a "
    "frozen greedy test every 100 episodes; mountain car trained in rounds (all runs to 1000 episodes, then 3000, "
    "then the cap), acrobot run by run; resumable",
    {
        "mountain_car": TaskBudget(
            CONTROL_AGENTS,
            seeds=5,
            n_episodes=10_000,
            eval_every=100,
            n_test_episodes=10,
            agent_hyperparams={a: AUTHORS_VARIANT["mountain_car"] for a in AUTHORS_AGENTS},
            # DQN at 5e5 steps: 3 seeds each, then 10 (issue 25: does DQN-MLP diverge where DQN-kWTA does not?)
            agent_seeds={**{a: 3 for a in AUTHORS_AGENTS}, **{a: 10 for a in DQN_LONG}},
            agent_timesteps={a: 500_000 for a in DQN_LONG},
            checkpoint_every=100_000,
            dqn_checkpoint_every=10_000,
            test=MOUNTAIN_CAR_PROBED_TEST,
        ),
        "acrobot": TaskBudget(
            ACROBOT_AGENTS,
            seeds=5,
            n_episodes=5_000,
            eval_every=100,
            n_test_episodes=1,
            agent_hyperparams={a: AUTHORS_VARIANT["acrobot"] for a in AUTHORS_AGENTS},
            agent_seeds={**{a: 3 for a in AUTHORS_AGENTS}, **{a: 3 for a in DQN_LONG}},
            agent_timesteps={a: 500_000 for a in DQN_LONG},
            checkpoint_every=100_000,
            dqn_checkpoint_every=10_000,
            test=ACROBOT_PROBED_TEST,
        ),
    },
    rounds=[
        ("mountain_car", CONTROL_SARSA_AGENTS, 1000),
        ("mountain_car", ("dqn-mlp",), None),
        ("mountain_car", CONTROL_SARSA_AGENTS, 3000),
        ("mountain_car", CONTROL_SARSA_AGENTS, None),
        # acrobot: each SARSA run to its end, one after another. Rounds would leave every run
        # paused with a checkpoint of 3-6 MB (8400 / 16,800 hidden units) to commit each session.
        ("acrobot", ("dqn-mlp",), None),
        ("acrobot", CONTROL_SARSA_AGENTS, None),
        # DQN with the paper's kWTA network (2604 / 8400 hidden units, torch autograd) costs
        # 0.2 (mountain car) and 0.9 (acrobot) CPU hours per seed at the zoo's budgets
        # (benchmarks/kwta_selection.py; mountain car's first seeds took 29 minutes, against
        # DQN-MLP's 6): after the SARSA runs of both tasks, which test the paper's claims
        ("mountain_car", ("dqn-kwta",), None),
        ("acrobot", ("dqn-kwta",), None),
        ("mountain_car", DQN_LONG, None),
        ("acrobot", DQN_LONG, None),
    ],
    report="control",
)

#: every budget by name
BUDGETS: dict[str, Budget] = {**_PAPER_BUDGETS, CONTROL_BUDGET.name: CONTROL_BUDGET}
