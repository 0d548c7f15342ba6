//! Talking-face corpora (3DMEAD, MEAD, TA-MEAD, synthetic). Not built yet: see issue 3.
