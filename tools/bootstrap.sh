#!/usr/bin/env bash
# Create or update .venv at the repo root with everything dvsa needs (ROS 2 Jazzy from PyPI):
#   1. requirements.txt (run + test deps, and the build deps of src/dvsa_interfaces)
#   2. src/dvsa_interfaces, built with scikit-build-core into the venv prefix (--no-build-isolation)
#   3. every ament_python package under src/ (src/*/setup.py), editable
# A stamp (.venv/.dvsa-bootstrap-stamp) holds a hash of the inputs; when it matches, the script
# does nothing. Works from any cwd, needs no stdin, no sourcing afterwards.
#
#   bash tools/bootstrap.sh            # create or update
#   bash tools/bootstrap.sh --fresh    # delete .venv first
# Env: DVSA_PYTHON (default python3) is the interpreter the venv is made from.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)"
VENV="$REPO/.venv"
STAMP="$VENV/.dvsa-bootstrap-stamp"
PY="${DVSA_PYTHON:-python3}"
PIP_VERSION="26.3"

fresh=0
for arg in "$@"; do
  case "$arg" in
    --fresh) fresh=1 ;;
    -h|--help) sed -n '2,12p' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "bootstrap: unknown argument: $arg" >&2; exit 2 ;;
  esac
done

cd "$REPO"
start=$SECONDS

# One bootstrap at a time per checkout (parallel CI jobs, a test calling it twice).
if command -v flock >/dev/null 2>&1; then
  lock="${TMPDIR:-/tmp}/dvsa-bootstrap-$(printf '%s' "$REPO" | sha256sum | cut -c1-12).lock"
  exec 9>"$lock"
  flock 9
fi

# Everything that decides what ends up in the venv.
inputs_hash() {
  {
    echo "repo=$REPO"
    "$PY" -c 'import sys; print("python", sys.version, sys.base_prefix)'
    sha256sum requirements.txt tools/bootstrap.sh
    find src/dvsa_interfaces \( -name build -o -name __pycache__ -o -name '_skbuild' \) -prune \
      -o -type f ! -name '*.pyc' -print0 | LC_ALL=C sort -z | xargs -0 -r sha256sum
    find src -mindepth 2 -maxdepth 2 -name setup.py -print0 | LC_ALL=C sort -z | xargs -0 -r sha256sum
  } | sha256sum | cut -d' ' -f1
}

hash="$(inputs_hash)"
if [[ $fresh -eq 0 && -x "$VENV/bin/python" && -f "$STAMP" && "$(cat "$STAMP")" == "$hash" ]]; then
  echo "bootstrap: .venv up to date (${hash:0:12}), nothing to do [$((SECONDS - start)) s]"
  exit 0
fi

# Keep an outer environment (another venv, a sourced ROS install) out of the build.
unset PYTHONPATH PYTHONHOME AMENT_PREFIX_PATH CMAKE_PREFIX_PATH COLCON_PREFIX_PATH \
      ROS_DISTRO ROS_VERSION ROS_PYTHON_VERSION _ROS_WHEELS_BOOTSTRAP_COMPLETE || true
export VIRTUAL_ENV="$VENV" PIP_NO_INPUT=1 PIP_DISABLE_PIP_VERSION_CHECK=1
PIP=("$VENV/bin/python" -m pip)

if [[ $fresh -eq 1 ]] || ! { [[ -x "$VENV/bin/python" ]] && "$VENV/bin/python" -c 'pass' 2>/dev/null; }; then
  echo "bootstrap: creating $VENV with $("$PY" -V 2>&1)"
  rm -rf "$VENV"
  "$PY" -m venv "$VENV"
  "${PIP[@]}" install -q --upgrade "pip==$PIP_VERSION"
else
  echo "bootstrap: inputs changed, updating $VENV"
  rm -f "$STAMP"
fi

echo "bootstrap: installing requirements.txt"
"${PIP[@]}" install -q -r requirements.txt

echo "bootstrap: building src/dvsa_interfaces (scikit-build-core, ament_cmake + rosidl)"
"${PIP[@]}" install -q --no-build-isolation --no-deps --force-reinstall ./src/dvsa_interfaces

pkgs=()
for setup in src/*/setup.py; do
  [[ -f "$setup" ]] || continue
  pkgs+=("$(dirname "$setup")")
done
if [[ ${#pkgs[@]} -gt 0 ]]; then
  echo "bootstrap: installing editable: ${pkgs[*]}"
  editable=()
  for p in "${pkgs[@]}"; do editable+=(-e "./$p"); done
  "${PIP[@]}" install -q --no-build-isolation "${editable[@]}"
fi

echo "bootstrap: checking imports"
env -u VIRTUAL_ENV "$VENV/bin/python" -c "import rclpy, dvsa_interfaces.msg, dvsa_interfaces.srv"

echo "$hash" > "$STAMP"
names=("${pkgs[@]##*/}")
echo "bootstrap: .venv ready: $("$VENV/bin/python" -V 2>&1), rclpy + dvsa_interfaces" \
     "+ ${#pkgs[@]} editable package(s)${pkgs:+ (${names[*]})} [$((SECONDS - start)) s]"
