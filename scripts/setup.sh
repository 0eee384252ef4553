#!/usr/bin/env bash
# Installs what ms-graspcorrect needs on a fresh Debian machine without a GPU:
#   1. a CPU Vulkan driver (SAPIEN needs one even for state-only simulation): Mesa >= 25 lavapipe,
#      from bookworm-backports on Debian 12 (Mesa 22 is rejected by SAPIEN) or stock on Debian 13;
#   2. a virtual environment at .venv with the CPU build of torch and this package (+ test extras).
# Idempotent: a second run only checks. Run as root or with sudo available.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

mesa_major() { dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | sed 's/^[0-9]*://' | cut -d. -f1 || true; }

. /etc/os-release
glib=libglib2.0-0t64
if [ "${VERSION_CODENAME:-}" = "bookworm" ]; then glib=libglib2.0-0; fi
# Vulkan loader and driver; GL/GLib for the opencv-python that sapien pulls in; libusb for open3d.
packages=(mesa-vulkan-drivers libvulkan1 libegl1 libgl1 "$glib" libusb-1.0-0)
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
done
major=$(mesa_major)
if [ "${#missing[@]}" -gt 0 ] || [ -z "$major" ] || [ "$major" -lt 25 ]; then
    apt_target=()
    if [ "${VERSION_CODENAME:-}" = "bookworm" ]; then
        apt_target=(-t bookworm-backports)
        if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
            echo "setup: adding Debian bookworm-backports for Mesa 25 (lavapipe)"
            printf 'Types: deb\nURIs: http://deb.debian.org/debian\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
                | $SUDO tee /etc/apt/sources.list.d/ms-graspcorrect-backports.sources >/dev/null
        fi
    fi
    echo "setup: installing system packages: ${packages[*]}"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${apt_target[@]}" "${packages[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
stamp=.venv/.ms-graspcorrect-installed
want=$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1)
# The package's extras to install (scripts/test.sh adds ray, so that the Ray tests run); the stamp
# holds the hash and the extras installed, and extras once installed stay.
read -r had_hash had_extras 2>/dev/null < "$stamp" || true
extras=$(echo "${SETUP_EXTRAS:-test},${had_extras:-}" | tr ',' '\n' | sed '/^$/d' | sort -u | paste -sd, -)
if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv with $($PY --version)"
    "$PY" -m venv .venv
fi
if [ "${had_hash:-}" != "$want" ] || [ "${had_extras:-}" != "$extras" ]; then
    echo "setup: installing CPU torch and ms-graspcorrect into .venv (first time: a few minutes)"
    .venv/bin/python -m pip install -q --upgrade pip
    # The CPU wheel first: with no torch present, a bare `torch` requirement pulls a CUDA build.
    .venv/bin/python -m pip install -q "torch==2.13.0"
    .venv/bin/python -m pip install -q -e ".[$extras]"
    echo "$want $extras" > "$stamp"
fi
.venv/bin/python - <<'PY'
import sapien
summary = sapien.render.get_device_summary()
assert "Supported: 1" in summary, "no Vulkan device SAPIEN can use:\n" + summary
import open3d, cv2  # noqa: F401  (their shared libraries come from the system packages above)
import ms_graspcorrect, torch
print(f"setup: ok (torch {torch.__version__}, ms-graspcorrect {ms_graspcorrect.__version__}, Vulkan: lavapipe)")
PY
