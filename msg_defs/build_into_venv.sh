#!/bin/sh
# Build this interface package (light3dpose_msgs) with colcon from PyPI's ROS wheels and install
# it into the venv's own prefix: its Python package lands in the venv's site-packages, its
# libraries in <venv>/lib beside those of the rclpy wheels (found there as theirs are), so
# `from light3dpose_msgs.msg import Skeleton3DArray` works with no sourcing.
# Usage: sh msg_defs/build_into_venv.sh VENV [BUILD_DIR]. Never fails the caller: without a
# compiler or cmake it says why and exits 0 (light3dpose then runs without the typed topic).
set -u
VENV=$(cd "$1" && pwd)
BUILD=${2:-build/light3dpose_msgs}
HERE=$(cd "$(dirname "$0")" && pwd)
missing=""
for tool in cmake cc c++; do
    command -v "$tool" >/dev/null 2>&1 || missing="$missing $tool"
done
if [ -n "$missing" ]; then
    echo "light3dpose_msgs not built: no$missing on PATH (apt-get install cmake g++ and rerun" \
         "'make msgs'); everything else works, the node's ~/skeletons topic stays off"
    exit 0
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check \
    -r "$HERE/../requirements-msgs.txt" 2>&1 | grep -v "is ignored: it is neither" || true
start=$(date +%s)
log="$BUILD/build.log"
mkdir -p "$BUILD"
if PATH="$VENV/bin:$PATH" CMAKE_PREFIX_PATH="$VENV" AMENT_PREFIX_PATH="$VENV" \
    "$VENV/bin/colcon" --log-base "$BUILD/log" build --base-paths "$HERE" \
    --build-base "$BUILD" --install-base "$VENV" --merge-install \
    --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF >"$log" 2>&1 \
    && "$VENV/bin/python" -c "from light3dpose_msgs.msg import Skeleton3DArray" 2>>"$log"; then
    echo "light3dpose_msgs built into $VENV in $(( $(date +%s) - start )) s"
else
    echo "light3dpose_msgs not built (see $log); everything else works, the node's" \
         "~/skeletons topic stays off"
    tail -5 "$log"
fi
exit 0
