"""Recorded drives: replay a bag into the map offline, publish it into a running system, record one.

- :mod:`~slopemap.recording.opened`: a bag opened for replay, with the configuration adapted to its frames;
- :mod:`~slopemap.recording.replay`: every cloud through the service's pipeline, in this process;
- :mod:`~slopemap.recording.publish`: the bag's clouds and poses on the service's keys, in time;
- :mod:`~slopemap.recording.record`: the live input keys into a new bag.
"""
