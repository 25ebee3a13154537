"""Heavy dependencies are imported on demand: the models need neither OpenCV, Lightning,
scikit-learn nor matplotlib, and the alignment needs OpenCV only for its OpenCV backends."""
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("cv2", "lightning", "pytorch_lightning", "sklearn", "matplotlib")

PROBE = f"""
import json, sys
heavy = {HEAVY!r}
loaded = {{}}
for name in ("torchskin", "torchskin.models", "torchskin.fitting", "torchskin.align", "torchskin.layers"):
    __import__(name)
    loaded[name] = [m for m in heavy if m in sys.modules]
print(json.dumps(loaded))
"""


def _fresh_interpreter(code: str) -> dict:
    """The JSON that ``code`` prints last, run in a new interpreter (nothing imported yet)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    print(seen)
    return seen


def test_importing_the_models_loads_no_heavy_dependency():
    loaded = _fresh_interpreter(PROBE)
    assert loaded == {"torchskin": [], "torchskin.models": [], "torchskin.fitting": [], "torchskin.align": [],
                      "torchskin.layers": []}


LAZY = """
import json, sys
import torchskin
before = sorted(m for m in sys.modules if m.startswith("torchskin."))
model = torchskin.models.build_model("lambertian")
transformer = torchskin.layers.ScatteringParameterTransformer
try:
    torchskin.no_such_subpackage
    missing = None
except AttributeError as exc:
    missing = str(exc)
print(json.dumps({"before": before, "model": type(model).__name__, "transformer": transformer.__name__,
                  "sklearn": "sklearn" in sys.modules, "missing": missing, "all": sorted(torchskin.__all__)}))
"""


def test_subpackages_load_on_first_use():
    seen = _fresh_interpreter(LAZY)
    assert seen["before"] == []
    assert seen["model"] == "Lambertian"
    assert seen["transformer"] == "ScatteringParameterTransformer" and seen["sklearn"]
    assert "no_such_subpackage" in seen["missing"]
    packages = sorted(p.name for p in (REPO / "torchskin").iterdir() if (p / "__init__.py").exists() and p.name != "commands")
    assert sorted(set(seen["all"]) - {"__version__"}) == packages


def test_every_package_names_its_public_api():
    import ast
    import importlib

    for init in sorted((REPO / "torchskin").rglob("__init__.py")):
        name = ".".join(init.relative_to(REPO).parent.parts)
        tree = ast.parse(init.read_text())
        assert any(isinstance(n, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in n.targets)
                   for n in tree.body), f"{name} has no __all__"
        module = importlib.import_module(name)
        missing = [n for n in module.__all__ if not hasattr(module, n) and
                   importlib.util.find_spec(f"{name}.{n}") is None]
        assert not missing, f"{name}.__all__ names what it does not hold: {missing}"
        assert len(set(module.__all__)) == len(module.__all__), f"{name}.__all__ repeats a name"
