"""The simulation loop: one trial stepped, compiled whole, guarded, batched on threads."""
