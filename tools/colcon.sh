#!/usr/bin/env bash
# `make colcon`: builds the checkout as the ROS 2 package exo_adrc with colcon (colcon-ros
# from PyPI, in BIN, the venv's bin folder, so the venv's Python builds and runs it) in the
# workspace build/colcon/{build,install,log}, afresh each time, then checks the installed
# package the way `ros2 run exo_adrc NODE` would use it. Prints each check; exits 1 at the
# first that fails.
set -euo pipefail
bin=${BIN:?BIN must name the bin folder of the venv that holds colcon}
root=$(cd "$(dirname "$0")/.." && pwd)
ws=$root/build/colcon
pkg=exo_adrc
prefix=$ws/install/$pkg  # colcon's default isolated layout: one prefix per package
nodes=(exo_plant exo_trajectory exo_controller exo_metrics)

fail() {
    echo "make colcon: $*" >&2
    exit 1
}

rm -rf "$ws"
mkdir -p "$ws"
cd "$root"
# The checkout's root is the package, so the crawl of `.` stops there and never enters
# .venv, build/, results/ or mutants/.
start=$SECONDS
"$bin/colcon" --log-base "$ws/log" build --base-paths . --build-base "$ws/build" \
    --install-base "$ws/install" > "$ws/build.log" 2>&1 \
    || { tail -30 "$ws/build.log"; fail "colcon build failed (whole output: $ws/build.log)"; }
echo "make colcon: colcon built $pkg in $((SECONDS - start)) s into $ws/install" \
    "(output: $ws/build.log)"

built=$(cd "$ws/install" && find . -mindepth 1 -maxdepth 1 -type d -printf '%P\n')
[ "$built" = "$pkg" ] || fail "expected the one package $pkg in $ws/install, found: $built"
echo "make colcon: ok: $pkg is the only package built"

for script in exo "${nodes[@]}"; do
    [ -f "$prefix/lib/$pkg/$script" ] && [ -x "$prefix/lib/$pkg/$script" ] \
        || fail "$prefix/lib/$pkg/$script: missing or not executable"
    shebang=$(head -n 1 "$prefix/lib/$pkg/$script")
    [[ $shebang == "#!$bin/python"* ]] \
        || fail "$prefix/lib/$pkg/$script: runs $shebang, not the venv's Python in $bin"
done
echo "make colcon: ok: lib/$pkg/ holds exo ${nodes[*]}, executable, run by $bin/python"

[ -f "$prefix/share/ament_index/resource_index/packages/$pkg" ] \
    || fail "the ament index has no marker for $pkg"
cmp -s package.xml "$prefix/share/$pkg/package.xml" \
    || fail "$prefix/share/$pkg/package.xml is missing or differs from package.xml"
echo "make colcon: ok: the ament index marker and share/$pkg/package.xml are installed"

# The rest runs in the environment the workspace's setup script makes, without anything
# that points at the checkout (the venv's editable install stays behind the install's
# PYTHONPATH, so a module loaded from the checkout would show).
unset PYTHONPATH AMENT_PREFIX_PATH COLCON_PREFIX_PATH EXO_CONFIG_DIR
set +u  # colcon's setup scripts read unset variables
# shellcheck disable=SC1091
. "$ws/install/setup.sh"
set -u
cd "$ws"

# How ros2 run finds an executable (ros2pkg.api.get_executable_paths): the package's prefix
# from the ament index on AMENT_PREFIX_PATH, then the executables in its lib/<package>/.
# Then what each script does, as its own code does it: the distribution's console script,
# loaded; each module must come from the install.
"$bin/python" - "$prefix" "$pkg" "exo ${nodes[*]}" <<'EOF' \
    || fail "the installed package does not resolve to $prefix"
import os
import sys
from importlib.metadata import distribution
from pathlib import Path

from ament_index_python.packages import get_package_prefix

prefix, package, scripts = Path(sys.argv[1]), sys.argv[2], sorted(sys.argv[3].split())
found = Path(get_package_prefix(package))
if found != prefix:
    sys.exit(f"the ament index gives {found} for {package}, not {prefix}")
executables = sorted(p.name for p in (found / "lib" / package).iterdir() if os.access(p, os.X_OK))
if executables != scripts:
    sys.exit(f"{found}/lib/{package}/ holds the executables {executables}, not {scripts}")
print(f"make colcon: ok: as ros2 run looks them up, the ament index gives {package} the prefix "
      f"{found}, whose lib/{package}/ holds {' '.join(executables)}")
dist = distribution("exo-adrc")
where = Path(dist.locate_file(""))
if not where.is_relative_to(prefix):
    sys.exit(f"the distribution exo-adrc found is at {where}, not in {prefix}")
for entry in sorted(dist.entry_points.select(group="console_scripts"), key=lambda e: e.name):
    module = sys.modules[entry.load().__module__]
    if not Path(module.__file__).is_relative_to(prefix):
        sys.exit(f"{entry.name} loads {module.__file__}, not from {prefix}")
    print(f"make colcon: ok: {entry.name} loads {Path(module.__file__).relative_to(prefix)}")
EOF

lines=$("$prefix/lib/$pkg/exo" scenarios | wc -l) || fail "exo scenarios failed"
[ "$lines" -gt 0 ] || fail "exo scenarios listed nothing"
echo "make colcon: ok: lib/$pkg/exo scenarios lists $lines scenarios"

# A node started with a parameter file that is not there gets as far as rcl's argument
# parsing (rclpy.init) and stops there, before it makes a node: a start without a graph.
missing=$ws/no-such-params.yaml
for node in "${nodes[@]}"; do
    status=0
    output=$("$prefix/lib/$pkg/$node" --ros-args --params-file "$missing" 2>&1) || status=$?
    [ "$status" -ne 0 ] && [[ $output == *"Couldn't parse params file"* ]] \
        || { echo "$output" >&2; fail "$node did not start as expected (status $status)"; }
done
echo "make colcon: ok: ${nodes[*]} start from lib/$pkg/ and stop at rcl's refusal of a" \
    "missing --params-file"
echo "make colcon: all checks passed"
