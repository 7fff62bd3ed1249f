#!/usr/bin/env bash
# FMI API misuse of every FMU under AddressSanitizer and UndefinedBehaviorSanitizer: each FMU's generated
# sources (wrapper, model core, model file, model_vars.h: exactly what goes into its archive) are compiled
# together with tests/c/misuse_driver.c into one sanitized program, which is run; any sanitizer report
# (memory error, leak, undefined behaviour) or a wrong status fails the script. Takes well under a minute.
#   usage: .ci/sanitize.sh [PYTHON]     (default: .venv/bin/python, else python3)
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON="${1:-}"
if [ -z "$PYTHON" ]; then
    if [ -x .venv/bin/python ]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
CC="${CC:-cc}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

fmi_headers="$(PYTHONPATH=. "$PYTHON" -c 'from cdpr_cosim.fmu.build import fmi_headers_dir; print(fmi_headers_dir())')"
export ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:abort_on_error=0:exitcode=86"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:exitcode=87"
status=0
# NAME; NAME:ROBOT for the elastic plant, the sensors or the estimator generated for a robot file's n cables
# (-DCDPR_NCABLES=n), NAME:ROBOT:KEY=VALUE,... with those start values (the 3-cable estimator: the driver's
# inputs, 1 % wiggles that move a cable by 8 mm per 1 ms step, are no motion a platform on 3 cables can make; a
# filter that follows them, as the outlier gate's re-admission after nis_gate_steps does, ends at the Euler-angle
# singularity and discards the step; gated for good, it keeps its prediction); or NAME:KEY=VALUE,...
# for a variant staged with those start values (the controller's sway-damping law with the sampled design,
# Gauss-Seidel and Jacobi: the expm, the doubling and the held command)
for item in cdpr_plant cdpr_controller cdpr_trajectory cdpr_winch cdpr_drive cdpr_plant_elastic \
            cdpr_plant_elastic:robots/cogiro_catenary.toml cdpr_sensors cdpr_estimator \
            cdpr_sensors:robots/cogiro_8.toml cdpr_estimator:robots/cogiro_8.toml \
            cdpr_sensors:robots/suspended_3.toml "cdpr_estimator:robots/suspended_3.toml:nis_gate_steps=1000000" \
            cdpr_sensors:robots/robocrane_6.toml cdpr_estimator:robots/robocrane_6.toml \
            cdpr_quarter_chassis cdpr_quarter_wheel \
            "cdpr_controller:law=1,design=1,design_step=0.001,design_coupling=0" \
            "cdpr_controller:law=1,design=1,design_step=0.01,design_coupling=1" \
            "cdpr_controller:on_cable_loss=1,cable_loss_delay=0.002" \
            "cdpr_sensors:length_source=2" \
            "cdpr_estimator:stiffness[1]=1000000,stiffness[3]=1000000,stretch_tension_sigma=1"; do
    name="${item%%:*}"
    dir="$work/$(echo "$item" | tr ':/.,=' '_____')"
    defines="$(PYTHONPATH=. "$PYTHON" - "$item" "$dir" <<'PY'
import sys
from pathlib import Path

from cdpr_cosim.fmu.build import cable_defines, load_spec, resolve_starts, stage

name, _, extra = sys.argv[1].partition(":")
if extra and "=" in extra.partition(":")[0]:  # start values for a variant of the FMU
    spec = load_spec(name)
    starts = resolve_starts(spec, {k: float(v) for k, v in (kv.split("=") for kv in extra.split(","))})
elif extra and name in ("cdpr_sensors", "cdpr_estimator"):  # generated for the robot's n cables
    from cdpr_cosim.fmu.robot_plant import plant_equilibrium
    from cdpr_cosim.fmu.robot_sensing import sensing_spec
    from cdpr_cosim.scenario.robot import load_robot

    extra, _, values = extra.partition(":")
    robot = load_robot(extra)
    spec = sensing_spec(name, robot.ncables)
    overrides = {k: float(v) for k, v in (kv.split("=") for kv in values.split(","))} if values else None
    starts = resolve_starts(spec, overrides, robot.geometry, plant_equilibrium(robot))
elif extra:  # the elastic plant generated for the robot's n cables, at its resting start
    from cdpr_cosim.fmu.robot_plant import elastic_plant_spec, elastic_plant_starts, plant_equilibrium
    from cdpr_cosim.scenario.robot import load_robot
    from cdpr_cosim.system.drivetrain import elastic_plant_parameters

    robot = load_robot(extra)
    eq = plant_equilibrium(robot)
    spec = elastic_plant_spec(robot.ncables)
    starts = elastic_plant_starts(spec, robot.geometry, elastic_plant_parameters(robot.geometry, robot.drivetrain,
                                                                                 eq, 5e-4), eq)
else:
    spec = load_spec(name)
    starts = resolve_starts(spec)
stage(spec, starts, Path(sys.argv[2]))
print(" ".join(cable_defines(spec)))
PY
)"
    # shellcheck disable=SC2086  # $defines: zero or one -D flag
    "$CC" -std=c99 -g -O1 -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all \
        -Wall -Wextra -Werror $defines -I"$dir/sources" -I"$fmi_headers" "$dir"/sources/*.c tests/c/misuse_driver.c \
        -lm -lpthread -o "$dir/misuse_driver"
    if ! "$dir/misuse_driver" 2> "$dir/stderr.txt"; then
        echo "sanitize: $item FAILED" >&2
        cat "$dir/stderr.txt" >&2
        status=1
    elif grep -q "runtime error\|ERROR: AddressSanitizer\|ERROR: LeakSanitizer" "$dir/stderr.txt"; then
        echo "sanitize: $item: sanitizer report" >&2
        cat "$dir/stderr.txt" >&2
        status=1
    fi
done
exit "$status"
