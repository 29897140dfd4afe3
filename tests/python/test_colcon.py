"""The repository as a colcon workspace: launch_scripts/colcon_build.sh builds it with colcon
from pinned wheels, and the install tree is what ROS 2 tools expect:
- the ament index lists nash_msgs, nash_agent, nash_coordinator and nash_bench (a marker in
  share/ament_index/resource_index/packages, and share/<pkg>/package.xml), and
  ament_index_python, with the environment of install/setup.sh, finds the four packages in
  their own prefixes;
- the executables sit where `ros2 run <pkg> <exe>` looks (ros2run's rule: an executable file in
  <prefix>/lib/<pkg>/): nash_agent in nash_agent; nash_coordinator, nash_report, nash_sweep and
  nash_generate in nash_coordinator; nash_bench in nash_bench; found that way, each runs and
  prints its --help;
- the nash_msgs Python module imported with that environment is the one colcon installed.

The Cargo packages build into the repository's target/ (colcon_build.sh links their colcon
build directories to it), so after `cargo build --release` this costs the CMake build of
nash_msgs and a relink: a few minutes on 2 cores. NASH_COLCON_WS moves the workspace.
"""

import os
import subprocess
import unittest
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
WS = Path(os.environ.get("NASH_COLCON_WS", REPO / "target" / "colcon"))
PACKAGES = {
    "nash_msgs": [],
    "nash_agent": ["nash_agent"],
    "nash_coordinator": ["nash_coordinator", "nash_report", "nash_sweep", "nash_generate"],
    "nash_bench": ["nash_bench"],
}


def in_install_env(code):
    """Runs Python `code` with the environment of install/setup.sh (as a user's shell would)."""
    script = f'. "{WS}/install/setup.sh" && exec python -c "$0"'
    return subprocess.run(["bash", "-c", script, code], capture_output=True, text=True, timeout=60)


class ColconWorkspace(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        out = subprocess.run(["bash", str(REPO / "launch_scripts" / "colcon_build.sh")],
                             capture_output=True, text=True, timeout=1800)
        if out.returncode != 0:
            raise AssertionError(f"colcon_build.sh failed ({out.returncode}):\n{out.stdout[-3000:]}\n"
                                 f"{out.stderr[-3000:]}")
        print("\n  " + out.stdout.strip().splitlines()[-1])

    def test_ament_index_lists_the_packages(self):
        for pkg in PACKAGES:
            prefix = WS / "install" / pkg
            self.assertTrue((prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file(),
                            f"no ament index marker for {pkg}")
            self.assertTrue((prefix / "share" / pkg / "package.xml").is_file(), f"no package.xml of {pkg}")
        r = in_install_env("import json; from ament_index_python.packages import get_packages_with_prefixes as g; "
                           "print(json.dumps(g()))")
        self.assertEqual(r.returncode, 0, r.stderr)
        import json
        found = json.loads(r.stdout)
        for pkg in PACKAGES:
            self.assertEqual(Path(found.get(pkg, "")), WS / "install" / pkg, f"{pkg} not in the ament index: {found}")

    def test_executables_are_where_ros2_run_looks_and_run(self):
        # ros2run's lookup: ament_index_python's package prefix, then an executable file named
        # like the argument in <prefix>/lib/<package>.
        for pkg, exes in PACKAGES.items():
            for exe in exes:
                r = in_install_env(
                    "import os, sys; from ament_index_python.packages import get_package_prefix as p; "
                    f"d = os.path.join(p('{pkg}'), 'lib', '{pkg}'); e = os.path.join(d, '{exe}'); "
                    "assert os.path.isfile(e) and os.access(e, os.X_OK), e; os.execv(e, [e, '--help'])")
                self.assertEqual(r.returncode, 0, f"ros2 run {pkg} {exe} --help: {r.stderr[-2000:]}")
                self.assertIn("Usage", r.stdout, f"{pkg}/{exe} --help printed no usage:\n{r.stdout[:500]}")
                if exe in ("nash_agent", "nash_coordinator"):
                    self.assertIn("--ros-args", r.stdout)

    def test_nash_msgs_python_comes_from_the_install(self):
        r = in_install_env("import nash_msgs.msg as m; print(m.__file__); m.Join(run_id='x', player=1)")
        self.assertEqual(r.returncode, 0, r.stderr)
        self.assertIn(str(WS / "install" / "nash_msgs"), r.stdout)


if __name__ == "__main__":
    unittest.main()
