"""`reboot-push --root=outputs/goals/t_pipe \
    --repo_id=<user>/reboot_goals_t_pipe`: a dataset and its card to the Hub.

The episodes are packed into LeRobot v3 files in a staging copy, checked with stock LeRobot, and uploaded with
the card in one commit that `v3.0` then tags (`--branch=x` pushes to a branch and leaves `v3.0` alone). The
local copy is never changed. Offline (HF_HUB_OFFLINE=1) or with the Hub unreachable it stops with one line
naming the dataset, the revision and the fix (docs/hub.md).
"""

import logging
import sys
from dataclasses import dataclass, field

import draccus


@dataclass
class PushConfig:
    root: str  # local dataset folder (holds meta/info.json)
    repo_id: str | None = None  # <user or org>/<name>; default: the repo_id recorded in meta/reboot.json
    private: bool | None = None
    branch: str | None = None
    tags: list[str] = field(default_factory=list)
    push_videos: bool = True
    license: str = "apache-2.0"  # the card's licence (a Hub licence id, e.g. cc-by-4.0, mit)
    staging_dir: str | None = None  # where the packed copy is built (default: the system temp folder)


@draccus.wrap()
def push(cfg: PushConfig) -> None:
    from reboot_lerobot.data.hub import push_dataset
    from reboot_lerobot.errors import UserError

    try:
        url = push_dataset(
            cfg.root,
            cfg.repo_id,
            private=cfg.private,
            branch=cfg.branch,
            tags=cfg.tags or None,
            push_videos=cfg.push_videos,
            license=cfg.license,
            staging_dir=cfg.staging_dir,
        )
    except UserError as exc:
        print(f"reboot-push: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc
    print(url)


def main() -> None:
    from reboot_lerobot.cli.entry import run_cli

    logging.basicConfig(level=logging.INFO)
    run_cli(push)


if __name__ == "__main__":
    main()
