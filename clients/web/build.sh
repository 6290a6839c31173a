#!/usr/bin/env bash
# Builds the browser supervisor GUI into dist/ (and the Node test helper into dist-node/).
# Idempotent and quick: npm ci only when node_modules is missing or older than the lockfile.
# Needs node (20+), npm and protoc (Debian: apt-get install protobuf-compiler; it brings
# libprotobuf-dev, whose google/protobuf/timestamp.proto the frames proto imports).
set -euo pipefail
cd "$(dirname "$0")"

if [[ ! -d node_modules || package-lock.json -nt node_modules/.package-lock.json ]]; then
  npm ci --no-audit --no-fund
fi

command -v protoc >/dev/null || {
  echo "build.sh: protoc not found (apt-get install -y protobuf-compiler)" >&2
  exit 1
}
rm -rf src/gen
mkdir -p src/gen
protoc -I ../../proto \
  --plugin=protoc-gen-es=./node_modules/.bin/protoc-gen-es \
  --es_out=src/gen --es_opt=target=ts \
  ../../proto/surrogate/v1/*.proto

rm -rf dist dist-node
mkdir -p dist dist-node
./node_modules/.bin/esbuild src/main.ts --bundle --format=esm --target=es2022 \
  --minify --sourcemap --outfile=dist/app.js --log-level=warning
./node_modules/.bin/esbuild src/heartbeat-worker.ts --bundle --format=esm --target=es2022 \
  --minify --sourcemap --outfile=dist/heartbeat.js --log-level=warning
./node_modules/.bin/esbuild src/node/helper.ts --bundle --format=esm --platform=node \
  --target=node20 --outfile=dist-node/helper.mjs --log-level=warning
cp index.html style.css favicon.svg dist/
echo "build.sh: built $(pwd)/dist"
