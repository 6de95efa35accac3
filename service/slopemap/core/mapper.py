"""Placeholder, replaced by the pipeline in the next commit."""


class SlopeMapper:  # pragma: no cover
    pass
