"""Which cloud source each of a bag's PointCloud2 topics is: a replay maps a bag as the live service would.

The live service knows its sources by Zenoh key (``input.clouds``); a bag knows its clouds by ROS 2
topic. A source's topic is its ``topic`` when configured, else the topic zenoh-bridge-ros2dds
maps to its key: ``/<key>``, or ``/<key without {ns}/>`` for a bridge run with ``namespace = ns``.
One configured source and one cloud topic need no names to match. With no ``input.clouds``, the
bag's one cloud topic (or ``--cloud-topic``) is the source on ``keys.cloud``, as before.
"""

from __future__ import annotations

from collections.abc import Sequence

from slopemap.bag import BagError
from slopemap.config import ServiceConfig
from slopemap.pipeline import CloudInput, sources_of


def bridge_topics(source: CloudInput, ns: str) -> tuple[str, ...]:
    """The topics the ROS 2 bridge gives ``source``'s key: ``/<key>`` and, under ``ns``, ``/<rest>``."""
    key = source.key
    out = [f"/{key}"]
    if ns and key.startswith(ns + "/"):
        out.append(f"/{key[len(ns) + 1:]}")
    return tuple(out)


def _key_for(source: CloudInput, topic: str, ns: str) -> str | None:
    """The key ``topic``'s clouds have as ``source``'s (its own, or the key of a wildcard's that the
    bridge gives the topic); None when the topic is not the source's."""
    if source.topic is not None:
        return source.key if "/" + source.topic.lstrip("/") == topic else None
    if not source.wildcard:
        return source.key if topic in bridge_topics(source, ns) else None
    import zenoh  # whether a key matches an expression is Zenoh's own rule

    name = topic.lstrip("/")
    expr = zenoh.KeyExpr(source.key)
    for key in ([f"{ns}/{name}"] if ns else []) + [name]:
        if name and expr.intersects(zenoh.KeyExpr(key)):
            return key
    return None


def route_clouds(cfg: ServiceConfig, topics: Sequence[str], *, chosen: str | None = None) -> tuple[dict[str, CloudInput],
                                                                                                  list[str]]:
    """The configured cloud source of each routed topic, and notes on what is left out.

    Args:
        cfg: the configuration; ``input.clouds`` must not be empty (see the module for the default).
        topics: the bag's PointCloud2 topics.
        chosen: ``--cloud-topic``: route this topic alone.

    Returns:
        ``(routes, notes)``: topic -> its concrete source (a wildcard's source of that key), in the
        order of ``topics``; one line for each topic no source takes and each source no topic feeds.

    Raises:
        BagError: no topic is any source's, or one topic is several sources'.
    """
    sources = sources_of(cfg)
    ns = cfg.keys.ns
    candidates = [chosen] if chosen is not None else list(topics)
    routes: dict[str, CloudInput] = {}
    fed: set[int] = set()  # indices of the sources a routed topic feeds
    if len(sources) == 1 and len(candidates) == 1:
        only, topic = sources[0], candidates[0]
        hits_of = {topic: [(0, _key_for(only, topic, ns) or (only.key if not only.wildcard else topic.lstrip("/")))]}
    else:
        hits_of = {t: [(i, k) for i, s in enumerate(sources) if (k := _key_for(s, t, ns)) is not None]
                   for t in candidates}
    for topic, hits in hits_of.items():
        if len(hits) > 1:
            raise BagError(f"{topic}: the topic is the clouds of {len(hits)} sources "
                           f"({', '.join(sources[i].name for i, _ in hits)}); give each source its own "
                           "input.clouds[].topic")
        if hits:
            i, key = hits[0]
            routes[topic] = sources[i].for_key(key)
            fed.add(i)
    if not routes:
        listed = ", ".join(f"{s.name} ({s.topic or ' or '.join(bridge_topics(s, ns))})" for s in sources)
        raise BagError(f"none of the bag's PointCloud2 topics ({', '.join(candidates) or 'none'}) is the topic of a "
                       f"configured cloud source: {listed}; set input.clouds[].topic to the topic of each")
    notes = [f"{t}: no cloud source reads this topic; not replayed" for t in candidates if t not in routes]
    notes += [f"cloud source {s.name}: no topic of the bag feeds it" for i, s in enumerate(sources) if i not in fed]
    return routes, notes
