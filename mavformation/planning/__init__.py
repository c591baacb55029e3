"""planning layer of mavformation (see DESIGN.md §2)."""
