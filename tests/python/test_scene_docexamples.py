"""Every usage example of the YADE-side modules and their docs runs as written: the 'Usage' blocks of
the module doc strings of yadeview, engines, paraview and lammps, and the python blocks of
docs/YADE.md and docs/LAMMPS.md. The yade ones run in one `yade -n -x` process (each in a fresh
scene and a fresh working directory), the others here. Run from plain python3."""
import json
import os
import re
import shutil
import subprocess

import pytest

from conftest import INSIDE_YADE, SOURCE_DIR

YADE = shutil.which("yade")


def usageBlocks(module):
    """The literal blocks after a doc-string line 'Usage...::' of a yadefiber module (by file)."""
    path = os.path.join(SOURCE_DIR, "pkg", "fiber", "python", "yadefiber", module + ".py")
    import ast
    doc = ast.get_docstring(ast.parse(open(path).read()), clean=False)
    lines = doc.splitlines()
    out = []
    for k, l in enumerate(lines):
        if l.strip().startswith("Usage") and l.rstrip().endswith("::"):
            blk = []
            for m in lines[k + 1:]:
                if m.strip() and not m.startswith("    "):
                    break
                blk.append(m[4:])
            out.append(("%s.py usage %d" % (module, len(out) + 1), "\n".join(blk).strip() + "\n"))
    assert out, "no Usage:: block in %s" % path
    return out


def markdownBlocks(doc):
    text = open(os.path.join(SOURCE_DIR, "docs", doc)).read()
    return [("%s block %d" % (doc, k + 1), b) for k, b in enumerate(re.findall(r"```python\n(.*?)```", text, re.S))]


YADE_EXAMPLES = usageBlocks("yadeview") + usageBlocks("engines") + markdownBlocks("YADE.md")
PY_EXAMPLES = usageBlocks("paraview") + usageBlocks("lammps") + markdownBlocks("LAMMPS.md")

DRIVER = r"""
import json, os, sys, traceback
import __main__
from yade import plot
examples = json.load(open(sys.argv[1]))
out = {}
for k, (name, code) in enumerate(examples):
    d = os.path.join(sys.argv[2], "ex%d" % k)
    os.makedirs(d)
    os.chdir(d)
    O.reset()
    plot.reset()
    try:
        exec(compile(code, name, "exec"), __main__.__dict__)
        out[name] = "ok"
    except BaseException:
        out[name] = traceback.format_exc()
json.dump(out, open(os.path.join(sys.argv[2], "results.json"), "w"))
sys.stdout.flush()
os._exit(0)
"""


def yadeEnv():
    """The environment of a child yade: one OpenMP thread, this yadefiber first on the path."""
    import yadefiber
    env = dict(os.environ, OMP_NUM_THREADS="1")
    here = os.path.dirname(os.path.dirname(os.path.abspath(yadefiber.__file__)))
    env["PYTHONPATH"] = os.pathsep.join([here] + [os.path.abspath(p) for p in
                                                  os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


@pytest.fixture(scope="module")
def yadeResults(tmp_path_factory):
    if YADE is None or INSIDE_YADE:
        pytest.skip("needs the yade executable, from plain python3")
    d = tmp_path_factory.mktemp("docexamples")
    (d / "examples.json").write_text(json.dumps(YADE_EXAMPLES))
    (d / "driver.py").write_text(DRIVER)
    env = yadeEnv()
    r = subprocess.run([YADE, "-n", "-x", str(d / "driver.py"), str(d / "examples.json"), str(d)], env=env,
                       capture_output=True, text=True, timeout=600, cwd=str(d))
    assert r.returncode == 0 and (d / "results.json").exists(), r.stdout[-3000:] + r.stderr[-3000:]
    return json.loads((d / "results.json").read_text())


@pytest.mark.parametrize("name", [n for n, _ in YADE_EXAMPLES])
def test_yade_example_runs(yadeResults, name):
    assert yadeResults[name] == "ok", yadeResults[name]


@pytest.mark.parametrize("name, code", PY_EXAMPLES, ids=[n for n, _ in PY_EXAMPLES])
def test_python_example_runs(tmp_path, monkeypatch, name, code):
    if "lmp" in code and shutil.which("lmp") is None:
        pytest.skip("LAMMPS not installed")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, name, "exec"), {"__name__": "__example__"})


def test_readme_examples_run_as_two_sessions(tmp_path):
    """README.md's two yade blocks, each as the user runs it (its own `yade -n -x` process, to the
    interpreter's normal exit), the second in the first's directory: it loads the first's scene."""
    if YADE is None or INSIDE_YADE:
        pytest.skip("needs the yade executable, from plain python3")
    blocks = markdownBlocks("../README.md")
    assert len(blocks) == 2 and "O.save(" in blocks[0][1] and "O.load(" in blocks[1][1]
    env = yadeEnv()
    for k, (name, code) in enumerate(blocks):
        (tmp_path / ("session%d.py" % k)).write_text(code)
        r = subprocess.run([YADE, "-n", "-x", "session%d.py" % k], env=env, capture_output=True, text=True,
                           timeout=300, cwd=str(tmp_path))
        assert r.returncode == 0, "%s: exit %d\n%s%s" % (name, r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert (tmp_path / "vtk" / "fibers.pvd").exists() and (tmp_path / "vtk-resumed" / "fibers.pvd").exists()
