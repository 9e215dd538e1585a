"""Fault-injection campaigns: many scenarios x controllers, local processes or a Dask cluster.

``mmftc campaign SPEC --out DIR``; see :mod:`mmftc.campaign.spec` for the spec file,
:mod:`mmftc.campaign.runner` for execution and resuming, :mod:`mmftc.campaign.summary`
for the summary and plots.
"""

from mmftc.campaign.runner import Campaign, execute_run
from mmftc.campaign.spec import CampaignSpec, Run, expand, load_campaign_file, parse_campaign
from mmftc.campaign.summary import summarise, write_summary

__all__ = ["Campaign", "CampaignSpec", "Run", "execute_run", "expand", "load_campaign_file",
           "parse_campaign", "summarise", "write_summary"]
