# Shared by build-web, test-web and bench-web: the web app's build, Debian's chromium, and a
# `tuohy serve --device sim` of their own. Sourced, not run.

# shellcheck source=lib.sh
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
WEB="$ROOT/web"
export WEB
# The server binary: built from this repository unless TUOHY_BIN says otherwise.
TUOHY_BIN="${TUOHY_BIN:-$ROOT/gateway/target/release/tuohy}"
export TUOHY_BIN
# Browser tools must never download a browser: playwright-core does not, and this says so to any.
export PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 PUPPETEER_SKIP_DOWNLOAD=1

ensure_node() {
  command -v node >/dev/null 2>&1 || die "node is not installed; install Node.js 20 or newer"
  command -v npm >/dev/null 2>&1 || die "npm is not installed"
}

# npm ci when node_modules is missing or older than the lock file.
ensure_web_deps() {
  ensure_node
  if [ ! -d "$WEB/node_modules" ] || [ "$WEB/package-lock.json" -nt "$WEB/node_modules/.package-lock.json" ]; then
    say "npm ci (web/)"
    (cd "$WEB" && npm ci --no-audit --no-fund >&2)
  fi
}

ensure_chromium() {
  if [ ! -x /usr/bin/chromium ]; then
    say "installing Debian's chromium (apt-get install -y chromium)"
    if [ "$(id -u)" -eq 0 ]; then
      DEBIAN_FRONTEND=noninteractive apt-get install -y chromium >&2 ||
        { apt-get update >&2 && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium >&2; } ||
        die "cannot install chromium"
    else
      die "/usr/bin/chromium is missing; install it with: sudo apt-get install -y chromium"
    fi
  fi
}

ensure_tuohy() {
  [ -x "$TUOHY_BIN" ] || die "no tuohy binary at $TUOHY_BIN; build it (cd gateway && cargo build --release -p tuohy) or set TUOHY_BIN"
}

free_port() {
  node -e 'const s=require("net").createServer();s.listen(0,"127.0.0.1",()=>{console.log(s.address().port);s.close()})'
}

# Starts `tuohy serve --device sim` on a free port with a temp data dir serving web/dist; sets
# TUOHY_URL, TUOHY_CONFIG, SERVER_PID and SERVER_DIR. The caller's EXIT trap calls stop_server.
# SERVER_DEVICE (default sim) and SERVER_DATA (default a data dir in SERVER_DIR) change the device
# and where the sessions live.
start_server() {
  ensure_tuohy
  SERVER_DIR="$(mktemp -d "${TMPDIR:-/tmp}/tuohy-web.XXXXXX")"
  TUOHY_CONFIG="$SERVER_DIR/tuohy.toml"
  sed "s#^web_dir = .*#web_dir = \"$WEB/dist\"#" "$ROOT/config/tuohy.toml" > "$TUOHY_CONFIG"
  local port
  port="$(free_port)"
  TUOHY_URL="http://127.0.0.1:$port"
  "$TUOHY_BIN" serve --device "${SERVER_DEVICE:-sim}" --listen "127.0.0.1:$port" --data "${SERVER_DATA:-$SERVER_DIR/data}" --config "$TUOHY_CONFIG" \
    > "$SERVER_DIR/server.log" 2>&1 &
  SERVER_PID=$!
  export TUOHY_URL TUOHY_CONFIG SERVER_PID SERVER_DIR
  for _ in $(seq 1 100); do
    if ! kill -0 "$SERVER_PID" 2>/dev/null; then
      cat "$SERVER_DIR/server.log" >&2
      die "tuohy serve exited at start"
    fi
    if node -e "fetch('$TUOHY_URL/api/health').then(r=>process.exit(r.ok?0:1),()=>process.exit(1))" 2>/dev/null; then
      say "tuohy serve --device ${SERVER_DEVICE:-sim} at $TUOHY_URL (pid $SERVER_PID, data $SERVER_DIR)"
      return 0
    fi
    sleep 0.1
  done
  die "tuohy serve did not answer at $TUOHY_URL (log: $SERVER_DIR/server.log)"
}

stop_server() {
  if [ -n "${SERVER_PID:-}" ] && kill -0 "$SERVER_PID" 2>/dev/null; then
    kill "$SERVER_PID" 2>/dev/null || true
    for _ in $(seq 1 30); do kill -0 "$SERVER_PID" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$SERVER_PID" 2>/dev/null || true
  fi
  if [ -n "${SERVER_DIR:-}" ] && [ -d "$SERVER_DIR" ]; then rm -rf "$SERVER_DIR"; fi
}
