# Shared by the scripts: the repository's root, and a Rust toolchain that works on a fresh machine.
# Sourced, not run.

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export ROOT

# Each line says how long since the first script started (scripts it runs count from the same
# start), so a slow step shows in a log.
TUOHY_T0="${TUOHY_T0:-$(date +%s)}"
export TUOHY_T0
say() {
  local t=$(($(date +%s) - TUOHY_T0))
  printf '==> [%dm%02ds] %s\n' "$((t / 60))" "$((t % 60))" "$*" >&2
}
die() { printf 'error: %s\n' "$*" >&2; exit 1; }

ensure_rust() {
  if ! command -v cargo >/dev/null 2>&1 && [ -x "$HOME/.cargo/bin/cargo" ]; then
    export PATH="$HOME/.cargo/bin:$PATH"
  fi
  command -v cargo >/dev/null 2>&1 || die "cargo is not installed; install Rust (https://rustup.rs) and run this again"
  if command -v rustup >/dev/null 2>&1; then
    rustup component list --installed 2>/dev/null | grep -q '^clippy' || rustup component add clippy rustfmt >&2
  fi
}

# A Python virtual environment at $1 with the PyPI packages named after it.
ensure_python_venv() {
  local dir="$1"
  shift
  command -v python3 >/dev/null 2>&1 || die "python3 is not installed"
  if [ ! -x "$dir/bin/python" ]; then
    python3 -m venv "$dir" >&2 || die "cannot create a Python virtual environment (install python3-venv)"
  fi
  "$dir/bin/pip" install --quiet --disable-pip-version-check "$@" >&2 || die "cannot install $* from PyPI"
}

# Debian packages (apt-get, no recommends) when the command $1 is missing; the packages follow.
ensure_debian() {
  local cmd="$1"
  shift
  command -v "$cmd" >/dev/null 2>&1 && return 0
  [ "$(id -u)" -eq 0 ] || die "$cmd is missing; install it with: sudo apt-get install -y --no-install-recommends $*"
  say "installing Debian's $* (apt-get install -y --no-install-recommends)"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@" >&2 ||
    { apt-get update -qq >&2 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@" >&2; } ||
    die "cannot install $* with apt-get"
}
