"""slopemap's lab: the simulator, the demo, the benchmarks and the planner, apart from the service.

The lab imports the service (:mod:`slopemap`), never the other way round; the service's wheel and
image hold none of it. Its subcommands (``slopemap demo``, ``slopemap bench``) reach the service's
command line through the ``slopemap.commands`` entry point group.

- :mod:`~slopemap_lab.sim`: terrain scenes with ground truth, a ray-cast LiDAR, a simulated drive;
- :mod:`~slopemap_lab.demo`: the scenes driven through a real service and scored;
- :mod:`~slopemap_lab.bench`: benchmarks that print numbers;
- :mod:`~slopemap_lab.plan`: planning on the slope map, for the closed-loop demo;
- :mod:`~slopemap_lab.process`: ``slopemap serve`` as a child process (demo, benchmarks, tests);
- :mod:`~slopemap_lab.cli`: the lab's subcommands.
"""

__version__ = "0.1.0"
