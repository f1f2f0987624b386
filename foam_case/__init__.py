"""macfsi: foam_case package."""
