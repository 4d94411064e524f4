"""Campaigns: many runs of many scenarios. The campaign plan and its configuration record, the
runner (in process, a process pool or Dask), the SQLite store of every run, the worst-case
search over fault parameters, and how a campaign ends on Ctrl-C or a signal."""
