"""Console scripts: each `deepsight-*` name resolves to a callable taking no argument."""

import inspect
import tomllib

from tests.conftest import ROOT


def test_every_console_script_resolves():
    import importlib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert {"deepsight-train", "deepsight-evaluate", "deepsight-collect"} <= set(scripts)
    for name, target in scripts.items():
        module, attr = target.split(":")
        fn = getattr(importlib.import_module(module), attr)
        required = [p for p in inspect.signature(fn, follow_wrapped=False).parameters.values()
                    if p.default is inspect.Parameter.empty and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
        assert callable(fn) and not required, f"{name} -> {target} needs arguments {required}"
