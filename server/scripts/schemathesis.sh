#!/usr/bin/env bash
# Runs schemathesis (PyPI) against the server's OpenAPI document with a logged-in admin
# session: every documented operation is called with generated input; any 5xx fails.
#
#   server/scripts/schemathesis.sh [path/to/server-binary]
#
# Needs `schemathesis` on PATH (or SCHEMATHESIS=/path/to/schemathesis). Talks only to the
# server it starts on 127.0.0.1 and stops it at the end.
set -euo pipefail
BIN=${1:-target/debug/server}
ST=${SCHEMATHESIS:-schemathesis}
MAX_EXAMPLES=${MAX_EXAMPLES:-30}
DATA=$(mktemp -d)
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
ZPORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
"$BIN" --port "$PORT" --data-dir "$DATA" --web-dir "$DATA/web" --zenoh-listen "tcp/127.0.0.1:$ZPORT" \
    --seed-demo --login-max-failures 1000000 --argon2-memory-kib 1024 --argon2-iterations 1 >"$DATA/server.log" 2>&1 &
SERVER=$!
trap 'kill $SERVER 2>/dev/null || true; wait $SERVER 2>/dev/null || true; rm -rf "$DATA"' EXIT
for _ in $(seq 100); do curl -sf "http://127.0.0.1:$PORT/api/health" >/dev/null && break; sleep 0.1; done
LOGIN=$(curl -sf -c "$DATA/jar" -H 'content-type: application/json' \
    -d '{"email":"admin@demo.local","password":"demo"}' "http://127.0.0.1:$PORT/api/v1/auth/login")
CSRF=$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["csrf_token"])' "$LOGIN")
COOKIE=$(awk '$6 == "nmt_session" {print $7}' "$DATA/jar")
set +e
"$ST" run "http://127.0.0.1:$PORT/api/v1/openapi.json" \
    --url "http://127.0.0.1:$PORT" \
    --header "Cookie: nmt_session=$COOKIE" --header "X-CSRF-Token: $CSRF" \
    --exclude-path /api/v1/auth/logout \
    --checks not_a_server_error \
    --max-examples "$MAX_EXAMPLES" --seed 1 --no-color
RC=$?
set -e
if grep -q "request failed" "$DATA/server.log"; then
    echo "server logged internal errors:"; grep "request failed" "$DATA/server.log" | head -20
fi
exit $RC
