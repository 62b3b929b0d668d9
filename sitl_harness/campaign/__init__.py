"""``sitl-harness campaign``: a grid of seeded missions, run concurrently, summarised as in the paper.

One module per stage of a campaign:

- :mod:`~sitl_harness.campaign.grid`: the grid of configurations and runs, seeds and run ids (:func:`plan`);
- :mod:`~sitl_harness.campaign.execution`: each run as its own mission process, on a thread pool or a Dask
  cluster, with timeouts and the one warm-up (:func:`run_campaign`, :func:`execute_run`);
- :mod:`~sitl_harness.campaign.results`: ``results.csv`` and ``campaign.json``, what lets a campaign resume, and
  ``collisions.csv``, every collision of its completed runs explained;
- :mod:`~sitl_harness.campaign.report`: the summary table and the box plots.

The command line is :mod:`sitl_harness.campaign_cli`. The names below are the campaign's public ones;
``from sitl_harness.campaign import X`` finds each.
"""

from companion.strategy import STRATEGIES
from sitl_harness.campaign.execution import CampaignResult, MissionInterrupted, execute_run, run_campaign
from sitl_harness.campaign.grid import (
    CampaignConfig,
    CampaignError,
    CampaignRun,
    Configuration,
    Grid,
    default_timeout_s,
    plan,
    scenario_label,
)
from sitl_harness.campaign.report import (
    STRATEGY_COLOURS,
    SummaryRow,
    format_summary,
    plot_boxplots,
    summarise_rows,
    write_summary,
)
from sitl_harness.campaign.results import (
    MISLOCALISED_M,
    CollisionsFile,
    ResultRow,
    ResultsFile,
    commits_flown,
    read_results,
)

__all__ = [
    "MISLOCALISED_M",
    "STRATEGIES",
    "STRATEGY_COLOURS",
    "CampaignConfig",
    "CampaignError",
    "CampaignResult",
    "CampaignRun",
    "CollisionsFile",
    "Configuration",
    "Grid",
    "MissionInterrupted",
    "ResultRow",
    "ResultsFile",
    "SummaryRow",
    "commits_flown",
    "default_timeout_s",
    "execute_run",
    "format_summary",
    "plan",
    "plot_boxplots",
    "read_results",
    "run_campaign",
    "scenario_label",
    "summarise_rows",
    "write_summary",
]
