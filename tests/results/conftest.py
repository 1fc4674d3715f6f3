"""The output folder's own rules (harness/results/store.py): its lock, its temporaries, what it derives, no symbolic
links and no blocking reads. These tests build folders by hand; no engine runs."""
