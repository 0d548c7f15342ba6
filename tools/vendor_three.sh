#!/usr/bin/env bash
# Re-vendors the parts of three.js the browser viewer uses (MIT), from the npm registry.
set -euo pipefail
version=0.187.0
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
(cd "$tmp" && npm pack --silent "three@$version" >/dev/null 2>&1 && tar xzf "three-$version.tgz")
dst=viewer/vendor/three
rm -rf "$dst" && mkdir -p "$dst/build" "$dst/examples/jsm/loaders" "$dst/examples/jsm/utils"
cp "$tmp/package/LICENSE" "$dst/"
cp "$tmp/package/build/three.module.js" "$tmp/package/build/three.core.js" "$dst/build/"
cp "$tmp/package/examples/jsm/loaders/GLTFLoader.js" "$dst/examples/jsm/loaders/"
cp "$tmp/package/examples/jsm/utils/BufferGeometryUtils.js" "$tmp/package/examples/jsm/utils/SkeletonUtils.js" "$dst/examples/jsm/utils/"
echo "three.js $version" > "$dst/VERSION"
rm -rf "$tmp"
echo "vendored three.js $version into $dst"
