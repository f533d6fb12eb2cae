"""The controller node (issue 16): the swarm controller as its own process over Eclipse Zenoh.

``schema`` (the versioned wire format), ``transport`` (loopback-only sessions and key
expressions), ``build`` (the controller from a configure message), ``state`` (the resume
file), ``server`` (the loop). Imports neither the simulator nor MuJoCo.
"""
