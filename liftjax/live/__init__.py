"""The decoder on a live EMG stream over Lab Streaming Layer (docs/live.md)."""
