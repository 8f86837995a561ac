"""Read a log with python-can's LogReader (suffix-selected reader) and print the frame count."""
import sys

import can

n = 0
for _ in can.LogReader(sys.argv[1]):
    n += 1
print(n)
