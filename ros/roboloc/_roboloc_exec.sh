# Sourced by this package's node executables (not run on its own).
#
# roboloc_exec NODE_TYPE ARGS...: replaces the shell with `roboloc ARGS...`.  The roboloc on PATH
# is used first; else the one of this repository's virtual environment (.venv/bin/roboloc, two
# directories above this package).  Without either, one line on stderr and exit code 127.
# The caller sets `package_dir` to the directory of this package.
roboloc_exec() {
    node_type=$1
    shift
    if command -v roboloc >/dev/null 2>&1; then
        exec roboloc "$@"
    fi
    venv_roboloc="$package_dir/../../.venv/bin/roboloc"
    if [ -x "$venv_roboloc" ]; then
        exec "$venv_roboloc" "$@"
    fi
    repo_dir=$(cd "$package_dir/../.." 2>/dev/null && pwd) || repo_dir="$package_dir/../.."
    echo "$node_type: roboloc not found: no 'roboloc' on PATH and no ${repo_dir%/}/.venv/bin/roboloc;" \
        "install roboloc (pip install, or 'make setup' in the repository; docs/ros1.md)" >&2
    exit 127
}
