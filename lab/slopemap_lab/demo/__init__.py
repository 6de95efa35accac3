"""`slopemap demo`: the paper's scenes driven through a real service, the maps scored against truth.

- :mod:`~slopemap_lab.demo.run`: every scene in turn, then the report files;
- :mod:`~slopemap_lab.demo.scene_run`: one scene: its service, the simulated vehicle's drive, the scoring;
- :mod:`~slopemap_lab.demo.participants`: the vehicle's Zenoh session and the Status it paces itself on;
- :mod:`~slopemap_lab.demo.report`: acceptance checks, the table, strict JSON (pure functions);
- :mod:`~slopemap_lab.demo.bag`: one scene's drive as a rosbag2 bag, for ``slopemap replay`` (``--bag``).
"""
