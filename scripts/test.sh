#!/usr/bin/env bash
# The test command of the README: checks (and where it may, installs) the software Vulkan
# adapter the GPU tests run on, then runs every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."

# wgpu's Vulkan loader and Mesa warn without a runtime directory.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"

have_vulkan_icd() {
  ls /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json 2>/dev/null | grep -q .
}

if ! have_vulkan_icd; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "test.sh: no Vulkan driver found; installing mesa-vulkan-drivers (lavapipe)" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers >/dev/null
  else
    echo "test.sh: no Vulkan driver found. The GPU tests need one: install Mesa's software" >&2
    echo "  Vulkan driver (Debian/Ubuntu: sudo apt-get install mesa-vulkan-drivers) or a GPU driver." >&2
    exit 1
  fi
fi

# The simulator's and `infer --log`'s end-to-end tests decode their logs with the official
# MCAP tooling (protobuf support for the foxglove.Grid cost maps).
if ! python3 -c "import mcap, mcap_ros2, mcap_protobuf" 2>/dev/null; then
  echo "test.sh: installing the Python MCAP tooling (mcap, mcap-ros2-support, mcap-protobuf-support)" >&2
  if ! python3 -m pip --version >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-pip >/dev/null
  fi
  python3 -m pip install -q mcap mcap-ros2-support mcap-protobuf-support ||
    python3 -m pip install -q --break-system-packages mcap mcap-ros2-support mcap-protobuf-support
fi

# The Ray driver's test (tests/cli_ray.rs) runs it on a local Ray cluster.
if ! python3 -c "import ray" 2>/dev/null; then
  echo "test.sh: installing Ray (the dataset build driver's test)" >&2
  python3 -m pip install -q ray || python3 -m pip install -q --break-system-packages ray
fi

cargo test --workspace --all-targets --no-fail-fast "$@"
