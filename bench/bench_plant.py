"""Benchmark of the sampled plant and the controller law, with baselines in the same run.

(a) One scenario, the default loop of 50,000 samples: ``SampledPlant`` read / write,
    ``DelayedFeedbackController`` push / command, and a stand-in supervisor called at
    sparse events (every 5 s: a Fourier coefficient over 3 cycles and a ``set_pair``).
    Baseline: a hand-written plain-Python scalar RK4 loop of the same 2DOF delayed
    system (floats only, the delay from a list ring buffer).
(b) 1000 scenarios x 50,000 samples: ``BatchSampledPlant`` plus the controller law
    (``BatchDelayBuffer``, ``delayed_feedback``, ``saturate``). Baseline: the same RK4
    vectorised naively with numpy over the scenarios (timed on fewer samples and
    extrapolated).
(c) A drifting excitation against the constant one, measured in the same run
    (interleaved, best of ``--repeats``): the default plant's ``SampledPlant`` read /
    write alone, and the whole offline experiment (``run_scenario`` on
    config/paper_sim.yaml) with the excitation constant, a sweep from t = 0
    (``sweep_rate_hz_per_s`` 0.05), a ramp profile (0.05 Hz/s from 25 s to 45 s) and a
    +2 % step profile (at 30 s, in 1 ms, knots between samples). Target: a drifting
    run no slower than 2x the constant one.

Timings drift between runs on a shared machine: each figure is the best of
``--repeats`` runs, and the baselines are measured in the same run for ratios.

Usage::

    .venv/bin/python bench/bench_plant.py [--quick] [--sections abc]
"""

from __future__ import annotations

import os

# The matrices here are tiny (at most 12 x 12): OpenBLAS threads only add contention,
# and on a loaded 2-core machine they made the 5000 small expm of the batch build 5-20x
# slower. Set before numpy loads; an explicit setting in the environment wins.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.linalg  # noqa: E402, F401 -- before any timing: the core imports it on first use
from dr_controller.delay_law import (  # noqa: E402
    BatchDelayBuffer,
    DelayedFeedbackController,
    delayed_feedback,
    saturate,
    split_delay,
)
from dr_plant_sim.batch import BatchSampledPlant  # noqa: E402
from dr_plant_sim.config import AbsorberConfig, ActuatorConfig, PlantSimConfig  # noqa: E402
from dr_plant_sim.sampled import SampledPlant  # noqa: E402

NOMINAL_PAIR = (346.84, 0.070904)  # physics reference, section 5 [N/m, s]
DR_START_S = 5.0  # nominal DR from t = 5 s (passive before)
EVENT_EVERY_S = 5.0  # supervisor events


def default_config(**kwargs: object) -> PlantSimConfig:
    return PlantSimConfig(actuator=ActuatorConfig(gain_scale=0.95, extra_delay=0.8e-3), **kwargs)


def best_of(repeats: int, run: Callable[[], object]) -> tuple[float, float, object]:
    """Best and median wall time of ``repeats`` runs [s], and the last result."""
    times = []
    result: object = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times), result


# -- (a) one scenario --------------------------------------------------------------------


def single_loop(plant: SampledPlant, controller: DelayedFeedbackController) -> float:
    """Run the default loop; return RMS(x_p) over the last 3 cycles (a sanity figure)."""
    plant.reset()
    controller.reset()
    rate = plant.sample_rate_hz
    controller.enabled = False
    controller.set_pair(*NOMINAL_PAIR, from_sample=round(DR_START_S * rate), enabled=True)
    n = plant.n_samples
    window = 400  # 3 cycles at 7.5 Hz
    x_p = [0.0] * n
    x_a = [0.0] * n
    every = round(EVENT_EVERY_S * rate)
    for k in range(n):
        m = plant.read()
        x_p[k] = m.x_p
        x_a[k] = m.x_a
        controller.push(k, m.x_a)
        if k % every == every - 1 and k >= 3 * every:
            # Stand-in supervisor: G^ from the last 3 cycles, then re-propose the pair.
            t = np.arange(k + 1 - window, k + 1) / rate
            rotation = np.exp(-2j * math.pi * 7.53 * t)
            recent_a = x_a[k + 1 - window : k + 1]
            ratio = np.dot(recent_a, rotation) / np.dot(x_p[k + 1 - window : k + 1], rotation)
            assert math.isfinite(abs(ratio))
            controller.set_pair(*NOMINAL_PAIR, from_sample=k + 1)
        plant.write(controller.command(k).u)
    return math.sqrt(sum(x * x for x in x_p[-window:]) / window)


def plant_only(plant: SampledPlant) -> None:
    plant.reset()
    for _ in range(plant.n_samples):
        plant.read()
        plant.write(0.0)


def controller_only(controller: DelayedFeedbackController, n: int) -> None:
    controller.reset()
    controller.enabled = True
    controller.set_pair(*NOMINAL_PAIR)
    for k in range(n):
        controller.push(k, 1e-3)
        controller.command(k)


def python_rk4_loop(n: int) -> float:
    """Plain-Python scalar RK4 of the same loop (force held, delay from a ring list)."""
    m_p, k_p, c_p = 2.0, 8000.0, 4.0
    m_a, k_a, c_a, k_g, c_g = 0.5, 800.0, 1.5, 50.0, 0.3
    amplitude, w = 2.0, 2.0 * math.pi * 7.5
    period = 1.0e-3
    half = 0.5 * period
    gain, delay = NOMINAL_PAIR
    whole = math.floor(delay / period)
    alpha = delay / period - whole
    gain_scale = 0.95
    capacity = whole + 2
    ring = [0.0] * capacity
    start = round(DR_START_S / period)
    xp = xa = vp = va = 0.0

    def deriv(
        xp: float, xa: float, vp: float, va: float, f: float, u: float
    ) -> tuple[float, float, float, float]:
        spring = k_a * (xa - xp) + c_a * (va - vp)
        ap = (f - u - k_p * xp - c_p * vp + spring) / m_p
        aa = (u - spring - k_g * xa - c_g * va) / m_a
        return vp, va, ap, aa

    sin = math.sin
    last = 0.0
    for k in range(n):
        t = k * period
        ring[k % capacity] = xa
        u = 0.0
        if k >= start:
            u = gain_scale * gain * (
                (1.0 - alpha) * ring[(k - whole) % capacity]
                + alpha * ring[(k - whole - 1) % capacity]
            )
        f0 = amplitude * sin(w * t)
        f1 = amplitude * sin(w * (t + half))
        f2 = amplitude * sin(w * (t + period))
        a1 = deriv(xp, xa, vp, va, f0, u)
        a2 = deriv(xp + half * a1[0], xa + half * a1[1], vp + half * a1[2],
                   va + half * a1[3], f1, u)
        a3 = deriv(xp + half * a2[0], xa + half * a2[1], vp + half * a2[2],
                   va + half * a2[3], f1, u)
        a4 = deriv(xp + period * a3[0], xa + period * a3[1], vp + period * a3[2],
                   va + period * a3[3], f2, u)
        sixth = period / 6.0
        xp += sixth * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0])
        xa += sixth * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1])
        vp += sixth * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2])
        va += sixth * (a1[3] + 2.0 * a2[3] + 2.0 * a3[3] + a4[3])
        last = xp
    return last


# -- (b) many scenarios ------------------------------------------------------------------


def batch_configs(count: int) -> list[PlantSimConfig]:
    """Spread the default scenario's absorber coupling stiffness by +-5 %."""
    stiffness = np.linspace(760.0, 840.0, count)
    return [
        default_config(absorber=AbsorberConfig(stiffness=float(k)), seed=i)
        for i, k in enumerate(stiffness)
    ]


def batch_loop(plant: BatchSampledPlant, n: int) -> float:
    """Plant + controller law over all scenarios; returns the mean final RMS-ish |x_p|."""
    count = plant.n_scenarios
    rate = 1.0 / plant.sample_period
    buffer = BatchDelayBuffer(math.floor(1.0 * rate) + 2, count)
    gain = np.full(count, NOMINAL_PAIR[0])
    whole, alpha = split_delay(np.full(count, NOMINAL_PAIR[1] * rate))
    start = round(DR_START_S * rate)
    enabled = np.zeros(count, dtype=bool)
    x_p = np.zeros(count)
    for k in range(n):
        if k == start:
            enabled[:] = True
        m = plant.read()
        buffer.push(k, m.x_a)
        x_delayed = buffer.delayed_split(k, whole, alpha)
        u, _ = saturate(delayed_feedback(gain, x_delayed), 0.0)
        plant.write(np.where(enabled, u, 0.0))
        x_p = m.x_p
    return float(np.abs(x_p).mean())


def numpy_rk4_batch(count: int, n: int) -> float:
    """Naive numpy RK4 of the same loop over ``count`` scenarios (arrays of shape (S,))."""
    m_p, k_p, c_p = 2.0, 8000.0, 4.0
    m_a, c_a, k_g, c_g = 0.5, 1.5, 50.0, 0.3
    k_a = np.linspace(760.0, 840.0, count)
    amplitude, w = 2.0, 2.0 * math.pi * 7.5
    period = 1.0e-3
    half = 0.5 * period
    gain, delay = NOMINAL_PAIR
    whole = math.floor(delay / period)
    alpha = delay / period - whole
    capacity = whole + 2
    ring = np.zeros((capacity, count))
    start = round(DR_START_S / period)
    xp, xa, vp, va = (np.zeros(count) for _ in range(4))

    def deriv(xp, xa, vp, va, f, u):  # type: ignore[no-untyped-def]
        spring = k_a * (xa - xp) + c_a * (va - vp)
        return vp, va, (f - u - k_p * xp - c_p * vp + spring) / m_p, (
            u - spring - k_g * xa - c_g * va
        ) / m_a

    for k in range(n):
        t = k * period
        ring[k % capacity] = xa
        u = np.zeros(count)
        if k >= start:
            u = 0.95 * gain * (
                (1.0 - alpha) * ring[(k - whole) % capacity]
                + alpha * ring[(k - whole - 1) % capacity]
            )
        f0 = amplitude * math.sin(w * t)
        f1 = amplitude * math.sin(w * (t + half))
        f2 = amplitude * math.sin(w * (t + period))
        a1 = deriv(xp, xa, vp, va, f0, u)
        a2 = deriv(xp + half * a1[0], xa + half * a1[1], vp + half * a1[2],
                   va + half * a1[3], f1, u)
        a3 = deriv(xp + half * a2[0], xa + half * a2[1], vp + half * a2[2],
                   va + half * a2[3], f1, u)
        a4 = deriv(xp + period * a3[0], xa + period * a3[1], vp + period * a3[2],
                   va + period * a3[3], f2, u)
        sixth = period / 6.0
        xp = xp + sixth * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0])
        xa = xa + sixth * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1])
        vp = vp + sixth * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2])
        va = va + sixth * (a1[3] + 2.0 * a2[3] + 2.0 * a3[3] + a4[3])
    return float(np.abs(xp).mean())


# -- (c) drifting excitation ---------------------------------------------------------

#: Overrides of config/paper_sim.yaml for each excitation of (c).
DRIFT_CASES: dict[str, list[str]] = {
    'constant 7.5 Hz': [],
    'sweep 0.05 Hz/s from 0 s': ['plant_sim.excitation.sweep_rate_hz_per_s=0.05'],
    'ramp 0.05 Hz/s, 25-45 s': [
        'plant_sim.excitation.frequency_profile.times=[25.0, 45.0]',
        'plant_sim.excitation.frequency_profile.frequencies_hz=[7.5, 8.5]'],
    'step +2 % at 30 s in 1 ms': [
        'plant_sim.excitation.frequency_profile.times=[30.0004, 30.0014]',
        'plant_sim.excitation.frequency_profile.frequencies_hz=[7.5, 7.65]'],
}


def drift_section(repeats: int, duration: float) -> None:
    from pathlib import Path

    from dr_adaptation.runner import run_scenario
    from dr_adaptation.scenario import load_scenario

    path = Path(__file__).resolve().parents[1] / 'config' / 'paper_sim.yaml'
    scenarios = {name: load_scenario(path, [*overrides, f'plant_sim.duration={duration}'])
                 for name, overrides in DRIFT_CASES.items()}
    plants = {name: SampledPlant(s.plant) for name, s in scenarios.items()}
    run_scenario(scenarios['constant 7.5 Hz'])  # imports and caches out of the timing
    plant_times = {name: math.inf for name in scenarios}
    run_times = dict(plant_times)
    for _ in range(repeats):  # interleaved: a load change hits every case alike
        for name, scenario in scenarios.items():
            start = time.perf_counter()
            plant_only(plants[name])
            plant_times[name] = min(plant_times[name], time.perf_counter() - start)
            start = time.perf_counter()
            run_scenario(scenario)
            run_times[name] = min(run_times[name], time.perf_counter() - start)
    n = plants['constant 7.5 Hz'].n_samples
    base_plant, base_run = plant_times['constant 7.5 Hz'], run_times['constant 7.5 Hz']
    print(f'\n(c) drifting excitation, config/paper_sim.yaml, {n} samples, best of {repeats} '
          '(interleaved)')
    print(f'  {"excitation":28s} {"plant read+write":>22s} {"offline experiment":>24s}')
    worst = 0.0
    for name in scenarios:
        p, r = plant_times[name], run_times[name]
        worst = max(worst, r / base_run) if name != 'constant 7.5 Hz' else worst
        print(f'  {name:28s} {p:8.3f} s ({p / base_plant:4.2f}x) {p / n * 1e6:5.2f} us'
              f' {r:9.3f} s ({r / base_run:4.2f}x)')
    verdict = 'met' if worst <= 2.0 else 'NOT met'
    print(f'  target: a drifting experiment <= 2x the constant one: {verdict} '
          f'(worst {worst:.2f}x)')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--samples', type=int, default=50_000)
    parser.add_argument('--scenarios', type=int, default=1000)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--baseline-samples', type=int, default=5_000,
                        help='samples of the naive numpy batch baseline (extrapolated)')
    parser.add_argument('--quick', action='store_true', help='small sizes, one repeat')
    parser.add_argument('--sections', default='abc',
                        help='which sections to run, e.g. c (default abc)')
    args = parser.parse_args()
    if args.quick:
        args.samples, args.scenarios, args.repeats, args.baseline_samples = 5000, 100, 1, 1000
    n = args.samples
    duration = n / 1000.0

    affinity = len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else None
    print('machine')
    print(f'  {platform.platform()}, {platform.processor() or platform.machine()}')
    print(f'  nproc {affinity} (os.cpu_count {os.cpu_count()}), '
          f'load average {os.getloadavg()[0]:.2f}')
    print(f'  python {platform.python_version()}, numpy {np.__version__}, '
          f'scipy {scipy.__version__}, OPENBLAS_NUM_THREADS={os.environ["OPENBLAS_NUM_THREADS"]}')

    if 'c' in args.sections:
        drift_section(args.repeats, duration)
    if 'a' in args.sections:
        single_section(args, n)
    if 'b' in args.sections:
        batch_section(args, n)


def single_section(args: argparse.Namespace, n: int) -> None:
    duration = n / 1000.0
    config = default_config(duration=duration)
    print(f'\n(a) one scenario, {n} samples (default plant, 1 kHz, '
          f'passive then the nominal DR from {DR_START_S:g} s), best / median of {args.repeats}')
    start = time.perf_counter()
    plant = SampledPlant(config)
    controller = DelayedFeedbackController(config.sample_rate_hz, max_delay=1.0)
    print(f'  construction (sampled map, buffers):   {time.perf_counter() - start:.4f} s')
    best, med, rms = best_of(args.repeats, lambda: single_loop(plant, controller))
    print(f'  plant + controller + supervisor events: {best:.3f} s / {med:.3f} s  '
          f'({n / best:,.0f} steps/s, {best / n * 1e6:.2f} us/sample)  '
          f'RMS(x_p) last 3 cycles {rms:.3e} m')
    plant_best, _, _ = best_of(args.repeats, lambda: plant_only(plant))
    print(f'  plant read + write only:               {plant_best:.3f} s  '
          f'({plant_best / n * 1e6:.2f} us/sample)')
    ctrl_best, _, _ = best_of(args.repeats, lambda: controller_only(controller, n))
    print(f'  controller push + command only:        {ctrl_best:.3f} s  '
          f'({ctrl_best / n * 1e6:.2f} us/sample)')
    base_best, _, _ = best_of(args.repeats, lambda: python_rk4_loop(n))
    print(f'  baseline, plain-Python scalar RK4:     {base_best:.3f} s  '
          f'({n / base_best:,.0f} steps/s, {base_best / n * 1e6:.2f} us/sample)')
    scaled = best * 50_000 / n
    verdict = 'met' if scaled < 0.2 else 'NOT met'
    print(f'  target < 0.2 s for 50,000 samples: {verdict} ({scaled:.3f} s, scaled to 50,000)')



def batch_section(args: argparse.Namespace, n: int) -> None:
    duration = n / 1000.0
    count = args.scenarios
    print(f'\n(b) {count} scenarios x {n} samples (k_a spread +-5 %), plant + controller law')
    start = time.perf_counter()
    plant = BatchSampledPlant([c.model_copy(update={'duration': duration})
                               for c in batch_configs(count)])
    build = time.perf_counter() - start
    loop_start = time.perf_counter()
    batch_loop(plant, n)
    loop = time.perf_counter() - loop_start
    steps = count * n
    print(f'  build (one map per scenario):  {build:.2f} s')
    print(f'  loop:                          {loop:.2f} s  '
          f'({steps / loop:,.3g} scenario-steps/s, {loop / n * 1e6:.1f} us/sample)')
    print(f'  total:                         {build + loop:.2f} s')
    if count == 1000 and n == 50_000:
        verdict = 'met' if build + loop < 10.0 else 'NOT met'
        print(f'  target < 10 s for 1000 x 50,000 including the controller law: {verdict}')
    nb = min(args.baseline_samples, n)
    base_best, _, _ = best_of(1, lambda: numpy_rk4_batch(count, nb))
    print(f'  baseline, naive numpy RK4 over {nb} samples: {base_best:.2f} s '
          f'({count * nb / base_best:,.3g} scenario-steps/s; {base_best * n / nb:.1f} s '
          f'extrapolated to {n})')


if __name__ == '__main__':
    main()
