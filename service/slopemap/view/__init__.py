"""``slopemap view``: the live map in a browser, and in Foxglove.

A Zenoh client of a running service (never inside it):

- :mod:`~slopemap.view.model`: the tiles, window and track the view holds (pure, numpy);
- :mod:`~slopemap.view.frames`: the page's WebSocket protocol, binary tile frames and JSON requests;
- :mod:`~slopemap.view.palette`: render's colours and the layer table, handed to the page;
- :mod:`~slopemap.view.feed`: one namespace kept current from Zenoh;
- :mod:`~slopemap.view.server`: the aiohttp page server; ``assets/`` holds the page itself;
- :mod:`~slopemap.view.foxglove_bridge`: the same map for Foxglove (``--foxglove``).

No other library package imports this one.
"""
