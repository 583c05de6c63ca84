"""The core imports no environment and no method: they plug in through the registries."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import json, sys
import harness.cli, harness.report, harness.report.build, harness.executor, harness.protocol, harness.job
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in ("envs", "methods"))))
"""


def test_core_modules_load_no_env_or_method():
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         check=True, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert json.loads(out.stdout) == []


def test_core_source_names_no_env_or_method_module():
    offenders = []
    for path in (ROOT / "harness").rglob("*.py"):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if line.lstrip().startswith(("import envs", "from envs", "import methods", "from methods")):
                offenders.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert offenders == []
