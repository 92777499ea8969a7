"""``python -m agents.zoo train|enjoy|optimize ARGS``: rl-zoo3 with IMVEDQN and MADDPG registered."""

import sys

from agents.zoo.register import run

if __name__ == "__main__":
    try:
        sys.exit(run(sys.argv[1:]))
    except ValueError as exc:
        print(f"python -m agents.zoo: error: {exc}", file=sys.stderr)
        sys.exit(2)
