"""The tracking benchmark on synthetic walking sequences (`light3dpose eval --tracking`):
`scenes` (ground truth and detections), `metrics` (CLEAR-MOT, IDF1, jitter, lag), `benchmark`
(the run and the figure's data), `tables` (what is printed, the goals), `command` (the options)."""
