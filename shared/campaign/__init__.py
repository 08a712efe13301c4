"""Campaigns (docs/campaign.md): many random scenarios, run headless, summarised with intervals.

* ``profiles``: the documented distributions scenarios are drawn from;
* ``generate``: draws a scenario from a profile and a seed, checks it, writes its TOML;
* ``feasibility``: the reachability check every generated scenario passes before it is written;
* ``runner``: runs the scenarios as ``mobman run`` subprocesses, locally or on a Dask cluster;
* ``report``: success rates with Wilson intervals, failure causes, plots, campaign.json.
"""
