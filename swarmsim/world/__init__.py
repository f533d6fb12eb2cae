"""The world and its sensing: MjSpec assembly of arena and vehicles, targets, their field, noise."""
