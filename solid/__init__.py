"""macfsi: solid package."""
