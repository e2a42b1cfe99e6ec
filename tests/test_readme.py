"""The README's "Use from Python" block runs as written (users paste it into notebooks), and what
its comments claim holds: the observation, reward and cost shapes, the state views, a planner's
task taking effect, and the shipped policy driving the Sim for 10 s without a fall or a NaN. And
every command line in the README and docs/ names options its command has."""

import re
from pathlib import Path

import numpy as np
import torch

README = Path(__file__).resolve().parents[1] / "README.md"


def _use_from_python_block() -> str:
    text = README.read_text()
    section = text.split("## Use from Python", 1)[1]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "README: no python block under 'Use from Python'"
    return m.group(1)


def _claimed_shape(code: str, name: str) -> tuple:
    m = re.search(re.escape(name) + r" \((\d+), (\d+)\)", code)
    assert m, f"README block: no shape comment for {name}"
    return int(m.group(1)), int(m.group(2))


def test_readme_python_block_runs_and_its_comments_hold():
    code = _use_from_python_block()
    ns: dict = {}
    exec(compile(code, str(README) + ":Use from Python", "exec"), ns)

    out, host = ns["out"], ns["host"]   # from the first Sim (16 envs, default config)
    assert tuple(host["actor_obs"].shape) == _claimed_shape(code, "obs.actor")
    assert tuple(host["critic_obs"].shape) == _claimed_shape(code, "obs.critic")
    assert out.reward.shape == (16,) and out.cost.shape == (16, 5)
    assert {"terms", "episode"} <= set(out.info)
    assert host["base_pos"].shape == (16, 3) and host["box_pos"].shape == (16, 3)
    # the planner's task: envs 0 and 1 got its goals and were reset to its spawn
    np.testing.assert_allclose(host["final_goal"][:2], [[2.5, 0.0], [2.5, 0.3]], atol=1e-6)
    rel = host["box_pos"][:2, :2] - host["base_pos"][:2, :2]
    np.testing.assert_allclose(rel, [[1.0, 0.0], [1.0, 0.0]], atol=0.05)

    sim, obs = ns["sim"], ns["obs"]     # the shipped policy after its 500 steps
    assert obs.actor.shape == (16, 690) and torch.isfinite(obs.actor).all()
    # no env ended in the 500 steps (a fall, a base contact or a divergence resets it, which
    # restarts its step count), and every base stands above the fall height. The policy walks
    # crouched, 0.18-0.25 m above the terrain under the base, so a tighter height bar measures
    # the CPU's rounding, not a fall: 0.2 m held on one machine and not on another.
    np.testing.assert_array_equal(sim.state.episode_step.numpy(), 500)
    height = (sim.state.base_pos[:, 2] - sim.state.terrain_height)
    assert (height > sim.cfg.fall_height + 0.02).all(), height


_COMMANDS = ("corridorpush ", "python bench/", "python3 bench/")


def _documented_commands() -> list[list[str]]:
    """Every ``corridorpush ...`` and ``python bench/....py`` command in the code blocks of the
    README and docs/*.md, split into words, comments dropped (``a && b`` gives two commands)."""
    import shlex

    cmds = []
    for doc in [README, *sorted((README.parent / "docs").glob("*.md"))]:
        for block in re.findall(r"```(?:bash|sh)?\n(.*?)```", doc.read_text(), re.S):
            for line in block.replace("\\\n", " ").splitlines():   # continued lines joined
                for part in line.split("&&"):
                    if part.strip().startswith(_COMMANDS):
                        cmds.append(shlex.split(part, comments=True))
    return cmds


def test_documented_command_lines_name_options_that_exist():
    import subprocess
    import sys

    from corridorpush.cli import build_parser

    cmds = _documented_commands()
    assert len(cmds) >= 12, cmds
    parser, helps = build_parser(), {}
    for words in cmds:
        if words[0] == "corridorpush" and words[1] != "bench":
            parser.parse_args(words[1:])          # SystemExit (a test error) on an unknown option
            continue
        script = "bench/env_steps.py" if words[0] == "corridorpush" else words[1]
        assert (README.parent / script).is_file(), script
        if script not in helps:
            helps[script] = subprocess.run([sys.executable, script, "--help"], cwd=README.parent,
                                           capture_output=True, text=True, timeout=120).stdout
        for flag in (w for w in words if w.startswith("--")):
            assert re.search(re.escape(flag) + r"\b", helps[script]), (script, flag)


def test_no_command_takes_an_abbreviated_option(capsys):
    """``--trial 3`` is not ``--trials 3``: argparse's prefix matching is off in every command
    (an abbreviation that works today breaks, or changes meaning, once an option is added)."""
    import argparse

    import pytest

    from corridorpush import cli

    sub = next(a for a in cli.build_parser()._actions
               if isinstance(a, argparse._SubParsersAction))
    checked = 0
    for name, cmd in sub.choices.items():
        if name == "bench":        # hands its words to bench/env_steps.py: checked below
            continue
        for action in cmd._actions:                 # nothing required: only the prefix matters
            action.required = action.required and not action.option_strings
        for group in cmd._mutually_exclusive_groups:
            group.required = False
        longs = [o for a in cmd._actions for o in a.option_strings if o.startswith("--")]
        for opt in longs:
            short = opt[:-1]
            if len(short) < 4 or any(o != opt and o.startswith(short) for o in longs):
                continue
            _, extras = cmd.parse_known_args([short, "1"] + (["run"] if name == "curve" else []))
            assert short in extras, (name, opt)     # left unparsed, not taken for ``opt``
            checked += 1
    assert checked >= 40, checked
    with pytest.raises(SystemExit):
        cli.main(["bench", "--repeat", "1", "--steps", "0"])
    assert "unrecognized arguments: --repeat 1" in capsys.readouterr().err
