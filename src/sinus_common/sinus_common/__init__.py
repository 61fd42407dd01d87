"""What every node and tool of the workspace shares.

The graph's contract (`contract`: topic names, message types, QoS, expected publishers),
`joints` (joint order and the configuration error), `conversions` (message building and
reading), `gates` (the input checks), `safety` (watchdogs, intruder guards, statuses),
`params` (node parameters as validated structs), `node` (the node base and `main`),
`domains` (an isolated ROS domain per run and test), `yaml_errors`, and `testing` (the
pytest plugin). Imports no other package of the workspace.
"""
