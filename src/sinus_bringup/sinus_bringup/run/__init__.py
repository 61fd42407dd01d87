"""Orchestration: one scenario run of the whole graph, as processes in a domain of its own.

- `options`: RunOptions, what a run is asked to be (the command line's meaning);
- `graph`: which nodes a run starts and what "connected" means (plain data);
- `parameters`: every node's parameters, --params overrides, the configuration files;
- `processes`: starting, watching and stopping one node process; `two_hosts`: the
  network-namespace pair for a two-host run;
- `graph_node`: the run's own rclpy node (graph queries, start services, /clock);
- `launch`: starting the graph's processes and waiting until it is connected;
- `interventions`: --kill / --restart-after and --inject (`injector`, the node it starts);
- `stop`: the stop protocol (sources first, the recorder once it has everything);
- `coordinator`: `Run`, which runs those pieces in order and writes summary.json.
"""
