"""The campaign folder: its runs/ one record a file, resumable."""

import json
from dataclasses import replace
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from drake_fdi.campaign.config import CampaignConfig, loads_campaign

__all__ = []


def _done(runs: Path) -> set[int]:
    """The runs already written whole (a file that does not parse is redone)."""
    done = set()
    for path in runs.glob("run-*.json"):
        try:
            record = json.loads(path.read_text())
            done.add(int(record["index"]))
        except (OSError, ValueError, KeyError):
            path.unlink(missing_ok=True)
    return done


def _check_same_campaign(path: Path, config: CampaignConfig) -> None:
    """Refuses to resume into a folder whose runs belong to another campaign (only
    ``runs`` may change: more runs extend a campaign, its draws are per run)."""
    try:
        previous = loads_campaign(path.read_text())
    except (OSError, ValueError):
        previous = None
    mine = replace(config, runs=1)
    if previous is None or yaml_dump_typed(replace(previous, runs=1)) != (yaml_dump_typed(mine)):
        raise ValueError(
            f"{path.parent}: its runs/ belong to another campaign (its campaign.yaml differs "
            "in more than runs); use a new --out, or remove that folder to start over"
        )
