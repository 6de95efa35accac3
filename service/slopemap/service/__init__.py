"""The Zenoh shell around the pipeline: `slopemap serve`.

- :mod:`~slopemap.service.runtime`: the session, its declarations, threads and lifecycle;
- :mod:`~slopemap.service.publisher`: one snapshot out as tiles, costmap and GridMap;
- :mod:`~slopemap.service.queries`: the ``latest`` queryable;
- :mod:`~slopemap.service.session`: every Zenoh session config the project builds.
"""
