#!/usr/bin/env bash
# Run the whole test suite in the project's virtual environment (created if missing).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
source scripts/env.sh
# each test session gets its own ROS domain so parallel runs do not see each other
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 100 ))}
exec python -m pytest "$@"
