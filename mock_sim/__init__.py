"""A headless stand-in for the Udacity Term 3 simulator (PROTOCOL.md).

A separate program that happens to live here: it imports no other package of this project, so
a bug shared with the planner or the bridge cannot hide. Pure world step, traffic, incident
monitors, sim-side wire format and a websocket client.
"""
