#!/usr/bin/env bash
# Prepares a machine for SARTrust: the virtual environment in .venv with the package and its
# test tools, (for the browser tests) Debian's chromium, (for the PostgreSQL tests) Debian's
# postgresql and (for several workers behind a proxy and the TLS stack, docs/deploy.md) Debian's
# haproxy and caddy, and (for the client's type check and tests: --with-client) Debian's nodejs
# and npm with the pinned tools of package-lock.json in node_modules. Safe to run again.
#
# pip runs only when needed: when .venv is missing, when pyproject.toml or the Python version
# changed since the last install (a stamp file in .venv holds their hash), or with --reinstall.
# The package is installed editable, so code changes need no reinstall.
set -euo pipefail
cd "$(dirname "$0")/.."

with_browser=0
with_postgres=0
with_proxy=0
with_client=0
reinstall=0
for arg in "$@"; do
  case "$arg" in
    --with-browser) with_browser=1 ;;
    --with-postgres) with_postgres=1 ;;
    --with-proxy) with_proxy=1 ;;
    --with-client) with_client=1 ;;
    --reinstall) reinstall=1 ;;
    *) echo "setup: unknown option $arg (use --with-browser, --with-postgres, --with-proxy, --with-client, --reinstall)" >&2; exit 2 ;;
  esac
done

if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi

stamp=.venv/.sartrust-setup
want="$( { cat pyproject.toml setup.py; .venv/bin/python -VV; echo "extras: test,postgres"; } | sha256sum | cut -d' ' -f1)"
if [ "$reinstall" = 1 ] || [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  rm -f "$stamp"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e '.[test,postgres]'
  echo "$want" > "$stamp"
fi

if [ "$with_browser" = 1 ] && ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq chromium >/dev/null
  else
    echo "setup: chromium is missing; install Debian's chromium package (sudo apt-get install chromium)" >&2
    exit 1
  fi
fi

# the PostgreSQL tests start a throwaway cluster with Debian's server binaries (tests/pg.py)
if [ "$with_postgres" = 1 ] && ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq postgresql >/dev/null
  else
    echo "setup: PostgreSQL is missing; its tests are skipped (sudo apt-get install postgresql)" >&2
  fi
fi

# several workers behind a reverse proxy (deploy/haproxy.cfg; tests/live/test_shard.py) and
# the production stack's TLS proxy (deploy/Caddyfile; tests/deploy/test_stack.py)
if [ "$with_proxy" = 1 ] && { [ ! -x /usr/sbin/haproxy ] || [ ! -x /usr/bin/caddy ]; }; then
  if [ "$(id -u)" = 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq haproxy caddy >/dev/null
  else
    echo "setup: HAProxy or Caddy is missing; their tests are skipped (sudo apt-get install haproxy caddy)" >&2
  fi
fi

# the browser client's type check (tsc --checkJs over static/js) and its unit tests (node --test):
# node and npm from Debian, the pinned typescript of package-lock.json by `npm ci`, again only
# when the lock file changed (a stamp in node_modules holds its hash)
if [ "$with_client" = 1 ]; then
  if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ]; then
      export DEBIAN_FRONTEND=noninteractive
      apt-get update -qq
      apt-get install -y -qq nodejs npm >/dev/null
    else
      echo "setup: node or npm is missing; install Debian's nodejs and npm packages (sudo apt-get install nodejs npm)" >&2
      exit 1
    fi
  fi
  client_stamp=node_modules/.sartrust-setup
  client_want="$( { cat package-lock.json; node --version; } | sha256sum | cut -d' ' -f1)"
  if [ "$reinstall" = 1 ] || [ ! -f "$client_stamp" ] || [ "$(cat "$client_stamp")" != "$client_want" ]; then
    npm ci --no-audit --no-fund --loglevel=error
    echo "$client_want" > "$client_stamp"
  fi
fi
