"""`reboot-push --root=outputs/goals/t_pipe --repo_id=<user>/reboot_goals_t_pipe`: a dataset and its card to the Hub.

Offline (HF_HUB_OFFLINE=1) it stops at once with a clear message and leaves the local copy untouched.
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


@draccus.wrap()
def push(cfg: PushConfig) -> None:
    from reboot_lerobot.data.hub import HubOfflineError, push_dataset

    try:
        url = push_dataset(cfg.root, cfg.repo_id, private=cfg.private, branch=cfg.branch, tags=cfg.tags or None,
                           push_videos=cfg.push_videos)
    except HubOfflineError as exc:
        print(f"reboot-push: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc
    print(url)


def main() -> None:
    from reboot_lerobot.cli.entry import run_cli

    logging.basicConfig(level=logging.INFO)
    run_cli(push)


if __name__ == "__main__":
    main()
