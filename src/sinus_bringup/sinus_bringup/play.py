"""Play a recorded run back into a live graph, as `ros2 bag play` does.

    ./env.sh python -m sinus_bringup.play BAG [--rate R] [--loop] [--topics T ...]
        [--exclude-topics T ...] [--start-offset S] [--remap OLD:=NEW ...] [--clock [HZ]]
        [--wait-for-subscribers [T ...]]

(also `ros2 run sinus_bringup play ...`). The command; the player is
`sinus_bringup.record.play`.
"""

from __future__ import annotations

from sinus_bringup.record.play import main

__all__ = ["main"]

if __name__ == "__main__":
    raise SystemExit(main())
