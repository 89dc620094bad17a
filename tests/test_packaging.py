"""The distribution installs one top-level name, `quadswarm`, and nothing generic such as `gcs`."""
from __future__ import annotations

import subprocess
import sys
import zipfile

from tests.agentproc import REPO


def test_wheel_has_one_top_level_name(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "--wheel-dir", str(tmp_path), REPO], check=True, capture_output=True, timeout=300)
    (wheel,) = tmp_path.glob("quadswarm-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert tops == {"quadswarm"}, tops
    # every room and its data made it in, under the namespace
    for want in ("quadswarm/cli.py", "quadswarm/sitl/agent.py", "quadswarm/gcs/service.py",
                 "quadswarm/formation/shapes.py", "quadswarm/sitl/data/gains.json",
                 # the live view's page is served from the package itself
                 "quadswarm/gcs/view/server.py", "quadswarm/gcs/view/static/index.html",
                 "quadswarm/gcs/view/static/view.js"):
        assert want in names, want
