"""The review folder: a static page anyone can open (``writer``: the recording and the figures;
``pages``: its HTML; ``cli``: ``smap-explorer review``).
"""
