"""Waypoint plans: the per-vehicle MAVLink missions, geofences and rally points a formation exports.

Named "waypoint plans" (never "missions") so they stay distinct from the project's TOML mission files:
`items` holds the flavour-neutral item values, `export` builds one plan per vehicle from a planned
formation, `qgc_plan` and `wpl` read and write QGroundControl's two file formats, `import_plan` turns a
QGroundControl plan back into a mission file. Pure values and files: no sockets, no pymavlink.
"""
