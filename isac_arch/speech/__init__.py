"""Speech: sound in, the recogniser's grammar from the lexicon, utterances cut from a stream (docs/speech.md).

``audio`` and ``vad`` need numpy and scipy only; ``decoder`` needs pocketsphinx (``make setup``)."""
