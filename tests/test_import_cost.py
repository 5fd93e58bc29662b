"""What a worker process imports.

The env, evaluation and Ray workers import torchrl_vg's collectors, evaluation, modules and video packages. None of
them builds an EMA or a diffusers pipeline, so none needs diffusers' pipelines and models or transformers: with them,
every worker's start cost 8.7 s of CPU and 4,460 modules on this machine, without them 4.8 s and 3,390 (they are
imported where an EMA or a pipeline is built: ``PolicyEMA``, ``VideoModelRefiner``, ``DiffusersVideoModel``).
"""

import json
import subprocess
import sys

WORKER_IMPORTS = "import torchrl_vg.collectors, torchrl_vg.evaluation, torchrl_vg.modules, torchrl_vg.video"
HEAVY = ("transformers", "diffusers.pipelines", "diffusers.models", "diffusers.training_utils")


def test_worker_imports_leave_out_diffusers_pipelines_and_transformers():
    code = (f"import json, sys; {WORKER_IMPORTS}; "
            f"print(json.dumps(sorted(m for m in sys.modules if any(m == h or m.startswith(h + '.') for h in {HEAVY!r}))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    heavy = json.loads(out.stdout.splitlines()[-1])
    assert heavy == [], f"a top-level import pulls {heavy[:5]} (+{max(0, len(heavy) - 5)}) into every worker: import it where it is used"

