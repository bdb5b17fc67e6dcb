"""The nodes' ROS-free core: `core.NodeCore` (synchronizer, stage order, counters,
diagnostics), `stages` (latest-only stage threads), `throttle` (throttled warnings),
`diagnostics` (the /diagnostics values), `tracker_timeout` (the tracker's timeout)."""
