"""The Zenoh shell around the core: `slopemap serve`."""
