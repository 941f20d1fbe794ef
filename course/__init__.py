"""The instructors' tools for the course as a whole (not part of the student release).

python -m course refresh             notebooks from their sources, checked outputs, exercises/
python -m course release --out DIR   the course as students get it
python -m course site --out DIR      the course's static site, every chapter executed in full
"""
