"""Planning on the slope map (numpy only): shortest-time paths that respect what each cell allows.

- :mod:`~slopemap_lab.plan.headings`: paths over (cell, heading bin) from ``headings_blocked`` and
  ``speed_limit``, with a cost for turning: the hillside crossed along its fall line, not across.

The demo's planner participant reads the map over Zenoh (:mod:`slopemap.client`) and plans with it.
"""

from slopemap_lab.plan.headings import HeadingPath, allowed_from_bits, cost_to_go, heading_steps, plan, step_costs

__all__ = ["HeadingPath", "allowed_from_bits", "cost_to_go", "heading_steps", "plan", "step_costs"]
