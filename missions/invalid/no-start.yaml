# error: unknown-landmark
mission: no-start
map: lake
task: Visit (70, 80), then return to the start.
