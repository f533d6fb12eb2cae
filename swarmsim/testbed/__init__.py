"""Testbed in the loop (issue 16): profiles, the world-side tracker and radio models, the link to the controller."""
