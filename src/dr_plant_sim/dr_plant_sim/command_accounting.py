"""How a sampled plant takes its commands, and what it counts: the plant_sim node's logic.

The ``plant_sim`` node is an adapter (parameters, topics, timers) around these two
classes and :class:`dr_plant_sim.sampled.SampledPlant`; both are plain Python, tested
without ROS (as ros2_control keeps a hardware component's logic out of the manager).

* :class:`LockstepStepper` (``mode: lockstep``): sample k is measured, the command
  answering k is awaited, then the plant advances by one sample. Commands that arrive
  early (the controller computes ahead) are kept until their sample; a command for a
  sample already applied, before the start or after the end is stale and counted.
* :class:`RealtimeStepper` (``mode: realtime``): a clock ticks once a sample and the
  latest command is applied; a command for an older sample than the one due counts as
  late, a tick with no command for its own sample as missing.
"""

from __future__ import annotations

from .sampled import Measurement, SampledPlant


class LockstepStepper:
    """Advance ``plant`` one sample per command, in sample order (lockstep).

    Parameters
    ----------
    plant : SampledPlant
        The plant, at its first sample.
    """

    def __init__(self, plant: SampledPlant) -> None:
        self.plant = plant
        self.n_samples = plant.n_samples
        self.started = False
        self.finished = False  #: the command of the last sample was applied
        self.stale = 0  #: commands ignored: for an applied sample, before start, after end
        self._commands: dict[int, float] = {}

    def start(self) -> Measurement:
        """Start the run: return sample 0's measurement (to publish)."""
        self.started = True
        return self.plant.read()

    def command(self, sample: int, u: float) -> list[Measurement]:
        """Take the command ``u`` [N] answering ``sample``.

        Returns
        -------
        list of Measurement
            The samples the plant advanced to, in order (to publish): none when the
            command is early (kept) or stale (counted), one or more when it was the one
            awaited (the early ones after it are applied too). After the last sample's
            command, :attr:`finished` is set and nothing more is measured.
        """
        plant = self.plant
        if sample < plant.sample or not self.started or self.finished:
            self.stale += 1
            return []
        commands = self._commands
        commands[sample] = u
        measured = []
        last = self.n_samples - 1
        while plant.sample in commands:
            k = plant.sample
            plant.write(commands.pop(k))
            if k == last:
                self.finished = True
                break
            measured.append(plant.read())
        return measured


class RealtimeStepper:
    """Apply the latest command once a sample, counting late and missing commands.

    Parameters
    ----------
    plant : SampledPlant
        The plant, at its first sample.
    """

    def __init__(self, plant: SampledPlant) -> None:
        self.plant = plant
        self.n_samples = plant.n_samples
        self.late = 0  #: commands for an older sample than the one due
        self.missing = 0  #: ticks with no command for their own sample
        self._latest_u = 0.0
        self._latest_sample = -1

    def start(self) -> Measurement:
        """Return sample 0's measurement (to publish)."""
        return self.plant.read()

    def command(self, sample: int, u: float) -> None:
        """Take the command ``u`` [N] answering ``sample`` (the newest one wins)."""
        if sample < self.plant.sample:
            self.late += 1
            return
        if sample >= self._latest_sample:
            self._latest_sample = sample
            self._latest_u = u

    def tick(self) -> Measurement | None:
        """Apply the latest command to the sample due; return the next measurement.

        None after the last sample (the run is over).
        """
        plant = self.plant
        k = plant.sample
        if self._latest_sample != k:
            self.missing += 1
        plant.write(self._latest_u)
        if k + 1 >= self.n_samples:
            return None
        return plant.read()
