"""What every layer shares: the kinds of bad input (`checks`), atomic files, fault points, statistics, GC tuning.
Imports nothing of jaxrl_cc; `_xla_cpu` (the CPU deadlock workaround) runs when jaxrl_cc is imported.
"""
