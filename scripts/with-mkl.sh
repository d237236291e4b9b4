#!/usr/bin/env bash
# Runs a command with Intel MKL available to the opt-in `mkl` cargo feature
# (DESIGN §9). MKL comes from PyPI into a virtual environment,
# target/mkl-venv (about 1.9 GB), made on first use:
#
#   scripts/with-mkl.sh cargo bench --bench sac --features mkl
#   scripts/with-mkl.sh cargo build --release --features mkl
#   scripts/with-mkl.sh target/release/guidec train --algo g-sac ...
#
# candle links MKL statically (intel-mkl-src's mkl-static-lp64-iomp), so
# the build needs the venv's pkg-config files and the binary needs its
# libiomp5.so at run time: both are set here (PKG_CONFIG_PATH,
# LD_LIBRARY_PATH). The default build uses neither.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${MKL_VENV:-target/mkl-venv}
if [ ! -f "$venv/lib/pkgconfig/mkl-static-lp64-iomp.pc" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet mkl-static==2026.2.0 mkl-include==2026.2.0 mkl-devel==2026.2.0 intel-openmp
fi
venv=$(cd "$venv" && pwd)
export PKG_CONFIG_PATH="$venv/lib/pkgconfig${PKG_CONFIG_PATH:+:$PKG_CONFIG_PATH}"
export LD_LIBRARY_PATH="$venv/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
exec "$@"
