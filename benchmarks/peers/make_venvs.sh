#!/bin/sh
# Create the falsification peers' virtual environments (avo_verify.bench.falsification, --peers).
# PSY-TaLiRo 3.2.0 needs attrs>=24.1; VerifAI pins attrs<23: each gets its own environment.
# The PSY-TaLiRo environment sees the project's interpreter packages (--system-site-packages),
# so the runner evaluates robustness with the project's own Evaluator.
# Usage (from the repository root): sh benchmarks/peers/make_venvs.sh [DIR]
set -e
DIR="${1:-$HOME/.cache/avo-verify/peers}"
PY="${PYTHON:-python}"
mkdir -p "$DIR"
"$PY" -m venv --system-site-packages "$DIR/staliro"
"$DIR/staliro/bin/pip" install "psy-taliro==3.2.0"
echo "PSY-TaLiRo: $DIR/staliro/bin/python (set AVO_VERIFY_PEER_STALIRO if DIR is not the default)"
