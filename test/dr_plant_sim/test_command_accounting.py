"""The plant_sim node's command logic without ROS (dr_plant_sim.command_accounting).

Reference: the plant driven directly, sample by sample, with the same commands
(SampledPlant.read / write in order), which the steppers must reproduce exactly
whatever order the commands arrive in; and the counts written out by hand.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from dr_plant_sim.command_accounting import LockstepStepper, RealtimeStepper
from dr_plant_sim.config import load_plant_config
from dr_plant_sim.sampled import SampledPlant

CONFIG = Path(__file__).resolve().parents[2] / 'config' / 'paper_sim.yaml'
N = 40


def _plant() -> SampledPlant:
    return SampledPlant(load_plant_config(CONFIG).model_copy(update={'duration': N / 1000.0}))


def _direct(commands: np.ndarray) -> list[tuple[float, float]]:
    """x_p, x_a of every sample of a plant written in order with ``commands``."""
    plant = _plant()
    out = []
    for k in range(plant.n_samples):
        m = plant.read()
        out.append((m.x_p, m.x_a))
        plant.write(float(commands[k]))
    return out


def test_lockstep_applies_early_commands_in_sample_order() -> None:
    commands = np.linspace(-1.0, 1.0, N)
    stepper = LockstepStepper(_plant())
    assert stepper.plant.n_samples == N
    measured = [stepper.start()]
    # The controller computes ahead: commands 1..3 arrive before 0, then the rest.
    assert stepper.command(2, commands[2]) == []
    assert stepper.command(1, commands[1]) == []
    assert stepper.command(3, commands[3]) == []
    advanced = stepper.command(0, commands[0])
    assert [m.sample for m in advanced] == [1, 2, 3, 4]  # 0..3 applied, 4 measured
    measured += advanced
    for k in range(4, N):
        measured += stepper.command(k, commands[k])
    assert stepper.finished and len(measured) == N
    assert [(m.x_p, m.x_a) for m in measured] == _direct(commands)  # bit for bit
    assert stepper.stale == 0


def test_lockstep_counts_stale_commands() -> None:
    stepper = LockstepStepper(_plant())
    assert stepper.command(0, 1.0) == []  # before the start
    stepper.start()
    stepper.command(0, 0.5)
    assert stepper.command(0, 9.0) == []  # sample 0 is applied already
    for k in range(1, N):
        stepper.command(k, 0.0)
    assert stepper.finished
    assert stepper.command(N - 1, 0.0) == []  # after the end
    assert stepper.stale == 3


def test_realtime_applies_the_latest_command_and_counts_late_and_missing() -> None:
    stepper = RealtimeStepper(_plant())
    measured = [stepper.start()]
    applied = np.zeros(N)
    # Sample 0: its command. Sample 1: none (missing; the latest, 0's, is applied again).
    stepper.command(0, 0.3)
    applied[0] = 0.3
    measured.append(stepper.tick())
    applied[1] = 0.3
    measured.append(stepper.tick())
    # Sample 2: a late command for sample 1, then its own.
    stepper.command(1, 5.0)
    stepper.command(2, -0.2)
    applied[2] = -0.2
    measured.append(stepper.tick())
    # Sample 3: its own and then one computed ahead for 4: the newest is applied.
    stepper.command(3, 0.1)
    stepper.command(4, 0.4)
    applied[3:] = 0.4
    measured += [stepper.tick() for _ in range(3, N)]
    assert measured[-1] is None  # the tick of the last sample ends the run
    assert stepper.late == 1
    # Missing: sample 1, sample 3 (its latest command is for 4), and 5..N-1.
    assert stepper.missing == 1 + 1 + (N - 5)
    # What the plant did: a plant written directly with the applied commands.
    assert [(m.x_p, m.x_a) for m in measured[:-1] if m is not None] == _direct(applied)
