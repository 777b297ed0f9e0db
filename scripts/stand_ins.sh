#!/usr/bin/env bash
# Print the stand-in packages of interfaces/* that this machine needs: those
# with no real package of their name on AMENT_PREFIX_PATH outside the
# workspace's own install/ (the wheels' venv, /opt/ros/... count). A real one
# is never shadowed. Usage: scripts/stand_ins.sh [WORKSPACE_ROOT]
set -euo pipefail
ROOT="$(cd "${1:-$(dirname "${BASH_SOURCE[0]}")/..}" && pwd)"

installed_elsewhere() {
    local prefix
    local IFS=:
    for prefix in ${AMENT_PREFIX_PATH:-}; do
        case "$prefix" in "$ROOT/install" | "$ROOT/install/"*) continue ;; esac
        [ -f "$prefix/share/ament_index/resource_index/packages/$1" ] && return 0
    done
    return 1
}

for xml in "$ROOT"/interfaces/*/package.xml; do
    [ -e "$xml" ] || continue
    pkg="$(basename "$(dirname "$xml")")"
    installed_elsewhere "$pkg" || echo "$pkg"
done
