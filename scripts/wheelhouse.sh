#!/usr/bin/env bash
# Build an offline wheelhouse for the device: binary wheels of every dependency for its
# architecture (default: 64-bit ARM Linux, CPython 3.11) plus the project's own wheel, so
# a device without network installs with
#   pip install --no-index --find-links WHEELHOUSE 'watchpose[hid,depthai]'
#
# Usage: scripts/wheelhouse.sh [OUT] [EXTRAS]      (defaults: wheelhouse/  hid,depthai)
# Environment: WHEEL_PYTHON (311), WHEEL_PLATFORMS (space-separated platform tags,
# default the manylinux aarch64 tags), PYTHON (the pip to run, python3).
# WHEELHOUSE_CHECK=1 only resolves (pip install --dry-run, no download): every dependency
# has a wheel for the platform or the command fails naming the one that has none.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-wheelhouse}"
extras="${2:-hid,depthai}"
py="${PYTHON:-python3}"
pyver="${WHEEL_PYTHON:-311}"
platforms="${WHEEL_PLATFORMS:-manylinux_2_28_aarch64 manylinux_2_17_aarch64 manylinux2014_aarch64}"

# the requirements of the project and its extras, from pyproject.toml
reqs=$("$py" - "$extras" <<'PY'
import sys, tomllib
proj = tomllib.load(open("pyproject.toml", "rb"))["project"]
out = list(proj["dependencies"])
for extra in filter(None, sys.argv[1].split(",")):
    if extra not in proj["optional-dependencies"]:
        sys.exit(f"wheelhouse: no extra {extra!r}; known: {', '.join(proj['optional-dependencies'])}")
    out += proj["optional-dependencies"][extra]
print("\n".join(out))
PY
)
plat_args=()
for p in $platforms; do plat_args+=(--platform "$p"); done
common=(--only-binary=:all: --implementation cp --python-version "$pyver" --abi "cp$pyver" "${plat_args[@]}")

mapfile -t req_list <<<"$reqs"
[ "${WHEELHOUSE_CHECK:-0}" = 1 ] || mkdir -p "$out"
missing=()
for req in "${req_list[@]}"; do
  if [ "${WHEELHOUSE_CHECK:-0}" = 1 ]; then
    # resolve only (metadata, no download): does REQ and everything it needs have a wheel?
    if "$py" -m pip install --dry-run --ignore-installed --quiet --target "$(mktemp -d)" \
        "${common[@]}" "$req" >/dev/null 2>&1; then
      echo "ok       $req"
    else
      echo "no wheel $req"; missing+=("$req")
    fi
    continue
  fi
  if ! "$py" -m pip download --quiet --dest "$out" "${common[@]}" "$req"; then
    # no binary wheel for this platform: keep the source so it can be built on the device
    mkdir -p "$out/sdist"
    "$py" -m pip download --quiet --no-deps --no-binary=:all: --dest "$out/sdist" "$req"
    missing+=("$req")
  fi
done
if [ "${WHEELHOUSE_CHECK:-0}" != 1 ]; then
  "$py" -m pip wheel --quiet --no-deps --wheel-dir "$out" .   # the project (pure Python)
  echo "wheelhouse: $(find "$out" -maxdepth 1 -name '*.whl' | wc -l) wheels in $out"
fi
if [ "${#missing[@]}" -gt 0 ]; then
  echo "no $platforms wheel for: ${missing[*]}" >&2
  echo "  (a download run keeps their sources in $out/sdist) build them once on the device or" >&2
  echo "  an arm64 machine and add them to the wheelhouse:" >&2
  echo "  pip wheel --no-deps --wheel-dir $out $out/sdist/*" >&2
  exit 3
fi
