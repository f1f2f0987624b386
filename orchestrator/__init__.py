"""macfsi: orchestrator package."""
