# Sourced by scripts/demo and scripts/test: make and use the project's virtual environment.
#
# System Pythons of Debian 12, Ubuntu 24.04 and Fedora refuse `pip install` outside a
# virtual environment (PEP 668), so the project installs into `.venv` (or $DOTGLOVE_VENV),
# created with $PYTHON (default python3) when missing. It sees the system's site-packages
# (--system-site-packages): what the system already has at a fitting version is reused,
# the rest pip installs into the environment. Reinstalls only when pyproject.toml changed.
venv_python() {
    local extras="$1"
    local py="${PYTHON:-python3}"
    local venv="${DOTGLOVE_VENV:-.venv}"
    if [ ! -x "$venv/bin/python" ]; then
        if ! "$py" -c "import ensurepip, venv" >/dev/null 2>&1; then
            if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
                echo "scripts: installing python3-venv" >&2
                apt-get update -qq
                DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv >/dev/null
            else
                echo "scripts: $py cannot make a virtual environment; install python3-venv" >&2
                return 1
            fi
        fi
        echo "scripts: creating $venv with $("$py" --version 2>&1)" >&2
        "$py" -m venv --system-site-packages "$venv"
    fi
    local stamp="$venv/.dotglove-installed"
    local want
    want="$(cat pyproject.toml | sha256sum | cut -c1-16)${extras}"
    if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
        echo "scripts: installing dotglove${extras} into $venv" >&2
        "$venv/bin/python" -m pip install -q --disable-pip-version-check -e ".${extras}"
        echo "$want" > "$stamp"
    fi
    VENV_PY="$venv/bin/python"
    VENV_BIN="$venv/bin"
}
