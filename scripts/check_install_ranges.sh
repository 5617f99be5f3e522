#!/bin/bash
# Does theta-sim install beside other versions of numpy and OpenCV, and work with them?
#   1. a fresh venv holding numpy 2.2.6 and opencv-python-headless 4.10.0.84 (older than constraints.txt pins,
#      inside pyproject.toml's ranges): `pip install --dry-run .` must keep both;
#   2. the same two versions layered under the project's .venv (they shadow its numpy and OpenCV): the tests of
#      the modules that use them most must pass.
# Needs the package index (PyPI) and the project's .venv (make test). Results: docs/installing.md.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
SCRATCH=$(mktemp -d)
trap 'rm -rf "$SCRATCH"' EXIT
PINS=("numpy==2.2.6" "opencv-python-headless==4.10.0.84")
PYTHON=${PYTHON:-python3.11}

"$PYTHON" -m venv "$SCRATCH/fresh"
"$SCRATCH/fresh/bin/pip" install --quiet "${PINS[@]}"
"$SCRATCH/fresh/bin/pip" install --quiet --dry-run --report "$SCRATCH/report.json" "$ROOT"
"$SCRATCH/fresh/bin/python" - "$SCRATCH/report.json" <<'PY'
import json, sys
wanted = {item["metadata"]["name"].lower(): item["metadata"]["version"] for item in json.load(open(sys.argv[1]))["install"]}
replaced = sorted(set(wanted) & {"numpy", "opencv-python-headless"})
print(f"pip install . would install {len(wanted)} packages; it would replace: {replaced or 'neither numpy nor OpenCV'}")
sys.exit(1 if replaced else 0)
PY

"$PYTHON" -m venv "$SCRATCH/layered"
"$SCRATCH/layered/bin/pip" install --quiet "${PINS[@]}"
SITE=$("$SCRATCH/layered/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
PROJECT_SITE=$("$ROOT/.venv/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
# After the layered venv's own packages: its numpy and OpenCV win, the rest comes from the project's venv.
echo "import site; site.addsitedir('$PROJECT_SITE')" > "$SITE/zz-theta-sim-venv.pth"
cd "$ROOT"
"$SCRATCH/layered/bin/python" -c "import numpy, cv2; print('layered: numpy', numpy.__version__, 'OpenCV', cv2.__version__)"
"$SCRATCH/layered/bin/python" -m pytest -q -p no:cacheprovider tests/test_hand_crop.py tests/test_perception.py \
    tests/test_dataset_check.py tests/test_render_job.py tests/test_torch_dataset.py tests/test_stack_views.py \
    tests/test_hsv_band.py tests/test_operator.py -k "not two_process and not shipped"
