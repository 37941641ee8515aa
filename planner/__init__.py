"""Pure planning core: telemetry schema, track and Frenet maths, scene, speed control,
trajectories, the rule-based safety check and the controller state machine.

Imports neither torch, asyncio nor websockets: the decision maker is injected as a Policy.
"""
