"""The ``#:`` descriptions read without :func:`inspect.getsource` equal those read with it."""

from __future__ import annotations

import importlib
import inspect
import textwrap
from pathlib import Path

import pytest
from dr_common.parameters import class_source_lines, field_comments
from pydantic import BaseModel

ROOT = Path(__file__).resolve().parents[2]
#: Every module of src/ that defines configuration models (the nodes' and the tools').
MODEL_MODULES = ('dr_plant_sim.config', 'dr_controller.config', 'dr_adaptation.config',
                 'dr_adaptation.study.config', 'dr_adaptation.recorder_node',
                 'dr_plant_sim.rig_link', 'dr_plant_sim.bag_player_node')


def _models() -> list[type[BaseModel]]:
    found: dict[str, type[BaseModel]] = {}
    for name in MODEL_MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError:  # a node module on a machine without ROS
            continue
        for value in vars(module).values():
            if (isinstance(value, type) and issubclass(value, BaseModel)
                    and value.__module__ == name):
                found[f'{name}.{value.__qualname__}'] = value
    return [found[key] for key in sorted(found)]


MODELS = _models()


def test_the_project_has_models_to_compare():
    assert len(MODELS) >= 20  # the plant's, controller's and supervisor's at least


@pytest.mark.parametrize('model', MODELS, ids=lambda m: f'{m.__module__}.{m.__qualname__}')
def test_class_source_lines_are_inspects(model):
    assert class_source_lines(model) == inspect.getsource(model).splitlines()


def test_classes_inspect_must_find_go_to_inspect(tmp_path, monkeypatch):
    # Nested, decorated, and defined twice: each as inspect.getsource has it.
    source = textwrap.dedent("""
        from pydantic import BaseModel


        class Outer(BaseModel):
            class Inner(BaseModel):
                depth: int = 1  #: nested


        def tag(cls):
            return cls


        @tag
        class Decorated(BaseModel):
            #: above
            size: float = 2.0


        class Twice(BaseModel):
            a: int = 0  #: first


        class Twice(BaseModel):  # noqa: F811
            b: int = 0  #: second


        class Multi(
            BaseModel,
        ):
            #: the rate
            rate: float = 1.0
            name: str = ''  #: the name
        """)
    (tmp_path / 'models_under_test.py').write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module('models_under_test')
    for model in (module.Outer, module.Outer.Inner, module.Decorated, module.Twice,
                  module.Multi):
        assert class_source_lines(model) == inspect.getsource(model).splitlines()
    assert field_comments(module.Multi) == {'rate': 'the rate', 'name': 'the name'}
