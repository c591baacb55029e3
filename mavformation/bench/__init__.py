"""bench layer of mavformation (see docs/architecture.md §1)."""
