"""The node framework: a process on the bus with a fixed-rate or event loop, a heartbeat, clean shutdown."""
