#!/usr/bin/env bash
# Pack every Python package the GPU runs need, beside the GPU machine's own jax,
# numpy, scipy and pillow, into one xz tarball that fits a lent machine's 64 MiB
# carry (about 50 MB: mujoco, mujoco-mjx, qpax, gymnasium, optax, brax with flax
# and orbax, daqp, quadprog, mink, matplotlib, tqdm; for CPython 3.12, x86-64).
#
#   tools/pack_gpu_site.sh            # here, with network: writes .gsite/gsite.tar.xz
#   # there (carry [".gsite"]), before tools/gpu_suite.sh:
#   mkdir -p /tmp/s && xz -d -T8 < .gsite/gsite.tar.xz | tar xf - -C /tmp/s && export PYTHONPATH=/tmp/s/gsite:$PWD
#
# .gsite/ is local only: add "/.gsite/" to .git/info/exclude.
set -euo pipefail
cd "$(dirname "$0")/.."
plat=(--python-version 3.12 --implementation cp --only-binary=:all:)
for p in manylinux_2_28_x86_64 manylinux_2_27_x86_64 manylinux_2_24_x86_64 manylinux_2_17_x86_64 \
         manylinux2014_x86_64 manylinux_2_12_x86_64 manylinux2010_x86_64 manylinux_2_5_x86_64 manylinux1_x86_64; do
  plat+=(--platform "$p")
done
wheels=$(mktemp -d)
site=$(mktemp -d)/gsite
python3 -m pip download -q "${plat[@]}" -d "$wheels" \
  mujoco==3.17.0 mujoco-mjx==3.17.0 qpax==0.1.4 gymnasium==1.4.0 optax==0.2.9 brax==0.14.2 \
  daqp==0.11.0 quadprog==0.1.14 mink==1.3.0 tqdm matplotlib
# the GPU machine's own builds stay: jax/jaxlib (CUDA), numpy, scipy, pillow; and
# what no GPU run imports (cloud storage clients, web servers)
(cd "$wheels" && rm -f jax-* jaxlib-* numpy-* scipy-* ml_dtypes-* opt_einsum-* pillow-* \
  google_* googleapis_* grpc* gcsfs-* aiohttp-* aiosignal-* aiohappyeyeballs-* frozenlist-* multidict-* \
  yarl-* propcache-* cryptography-* cffi-* pycparser-* requests* oauthlib-* pyasn1* proto_plus-* \
  opentelemetry_* urllib3-* certifi-* charset_normalizer-* idna-* websockets-* tzdata-*)
python3 -m pip install -q --no-index --no-deps --no-compile --ignore-requires-python --target "$site" "${plat[@]}" "$wheels"/*.whl
rm -rf "$site"/mujoco/experimental "$site"/mujoco/_render_filament* "$site"/bin  # viewers, not used there
mkdir -p .gsite
tar cf - -C "$(dirname "$site")" gsite | xz -T2 -6 > .gsite/gsite.tar.xz
ls -la .gsite/gsite.tar.xz
