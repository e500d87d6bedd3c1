"""localizer layer."""
