"""Log formats: one module a format, read as blocks of frames (numpy columns) in bounded memory.

May import: nothing of ``tools`` (a format knows its file, not the analysis).
"""
