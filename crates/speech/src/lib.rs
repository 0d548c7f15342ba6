//! Audio decoding and speech encoders (HuBERT, wav2vec 2.0, Whisper). Not built yet: see issue 5.
