#!/usr/bin/env bash
# The wheels the GPU stages carry in .whl: ../shared/device/wheels.sh (MuJoCo, MJX, Brax, tyro, ...)
# plus Gymnasium and its two small dependencies, which the env reads its walker2d_v5.xml from and
# the study's cross-simulator check runs (the GPU image has neither). Run from the repo root.
set -eu
bash ../shared/device/wheels.sh
python3 -m pip download -q --no-deps -d .whl gymnasium==1.4.0 farama-notifications==0.0.6 cloudpickle==3.1.3
ls .whl
