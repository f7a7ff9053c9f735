"""The parameter reference (``docs/parameters.md``), generated from the config models.

Names, defaults and allowed ranges come from the pydantic models the nodes declare
their parameters from; the meaning and unit of each is its ``#:`` comment in the model
(the same text ``ros2 param describe`` shows). A test fails when the file is stale;
regenerate it with::

    .venv/bin/python -m dr_adaptation.parameter_reference > docs/parameters.md

ROS-free.
"""

from __future__ import annotations

import json

from dr_common.parameters import leaf_descriptions, leaves, range_text
from dr_controller.config import ControllerConfig
from dr_plant_sim.config import PlantSimConfig
from dr_plant_sim.rig_link import HardwareBridgeConfig
from pydantic import BaseModel

from .config import SupervisorConfig

#: (node, model, what the section is) in the order of a scenario file.
SECTIONS: tuple[tuple[str, type[BaseModel], str], ...] = (
    ('plant_sim', PlantSimConfig, 'the simulated plant (1) and how the node runs it'),
    ('dr_controller', ControllerConfig, 'the delayed-feedback law u = g x_a(t - tau) (2)'),
    ('adaptation_supervisor', SupervisorConfig,
     'the supervisory routine: tuning (8), corrections (18)-(28), checks (29)-(32)'),
    ('hardware_bridge', HardwareBridgeConfig,
     'the rig bridge (not part of a scenario file; `-p` or its own parameter file)'),
)


def _default(value: object) -> str:
    if isinstance(value, str):
        return value or "''"
    return json.dumps(value)


def parameter_reference() -> str:
    """Return ``docs/parameters.md``: one table per node, every parameter of its model."""
    lines = [
        '# Parameters',
        '',
        'Generated from the configuration models by',
        '`python -m dr_adaptation.parameter_reference` (a test fails when this file is',
        "stale). Each node declares these as ROS parameters; the scenario file's section",
        'of that name',
        '(or `/**/NODE`, or `/**` for every node) sets them, and `ros2 param describe`',
        'shows the same meaning and range. Units are SI; equation numbers refer to',
        '[physics.md](physics.md).',
        '',
    ]
    for node, model, what in SECTIONS:
        defaults = model().model_dump(mode='json')
        described = leaf_descriptions(model)
        lines += [f'## `{node}`: {what}', '', '| parameter | default | allowed | meaning |',
                  '|---|---|---|---|']
        for name, info in leaves(model):
            value: object = defaults
            for part in name.split('.'):
                value = value[part]  # type: ignore[index]
            meaning = described[name].replace('|', '\\|')
            lines.append(f'| `{name}` | {_default(value)} | {range_text(info)} | {meaning} |')
        lines.append('')
    return '\n'.join(lines)


if __name__ == '__main__':
    print(parameter_reference(), end='')
