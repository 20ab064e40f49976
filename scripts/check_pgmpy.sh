#!/usr/bin/env bash
# Cross-check `sarp bp` against pgmpy (BeliefPropagation and VariableElimination) on seeded random
# tree networks, then time both on 20/100/500-node trees.
#   scripts/check_pgmpy.sh [check|timing|all] [extra args for check_pgmpy.py]
# SARP_PGMPY_VENV: the venv to use (default <repo>/.venv; created if missing).
# SARP_BIN: the sarp binary (default $CARGO_TARGET_DIR/debug/sarp). The sarp-context example
# `bp_json` takes the same arguments and can stand in, e.g.
#   SARP_BIN=$CARGO_TARGET_DIR/release/examples/bp_json scripts/check_pgmpy.sh
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="${SARP_PGMPY_VENV:-$root/.venv}"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import pgmpy" 2>/dev/null; then
    "$venv/bin/pip" install --quiet --disable-pip-version-check "pgmpy==1.1.2"
fi
export SARP_BIN="${SARP_BIN:-${CARGO_TARGET_DIR:-$root/target}/debug/sarp}"
mode="${1:-all}"
[ $# -gt 0 ] && shift
case "$mode" in
    check|timing) exec "$venv/bin/python" "$root/scripts/check_pgmpy.py" "$mode" "$@" ;;
    all)
        "$venv/bin/python" "$root/scripts/check_pgmpy.py" check "$@"
        "$venv/bin/python" "$root/scripts/check_pgmpy.py" timing ;;
    *) echo "usage: $0 [check|timing|all] [args]" >&2; exit 2 ;;
esac
