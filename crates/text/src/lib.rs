//! Text encoders (CLIP text tower, MiniLM) and the embedding cache. Not built yet: see issue 6.
