"""The handwriting library of isac-arch: what the digits (``isac_skill_writing``) and the letters
(``isac_skill_letters``) skills share. A library, not a skill: it registers no skill, only the page observer
(``isac_arch.observers: page``).

- :mod:`~isac_handwriting.strokes` - characters in the shared JSONL format (:class:`~isac_handwriting.strokes.Character`,
  the one reader, the one stratified sampler) and the teacher's pen path on the page
- :mod:`~isac_handwriting.ink`, :mod:`~isac_handwriting.page` - the ink (InkRecorder, pictures of the page) and the
  page observer with its writing lines
- :mod:`~isac_handwriting.teaching`, :mod:`~isac_handwriting.teacher` - teaching a character through the arm
- :mod:`~isac_handwriting.models` - the learning pipeline: knowledge and motion models, GP, RBF map, DMP
- :mod:`~isac_handwriting.skill` - the skills' base (:class:`~isac_handwriting.skill.HandwritingSkill`): learning a
  behaviour model from an episode, regenerating it, planning it on a line, judging the ink
- :mod:`~isac_handwriting.reading` - what the readers share: the ink's normalisation and pictures, reader
  features, jitter, the arm calibration, thresholds and reliability
- :mod:`~isac_handwriting.figures` - pictures of the models; :mod:`~isac_handwriting.build`,
  :mod:`~isac_handwriting.bench` - the offline builders' and the benchmarks' shared parts

Nothing is imported here: each module is imported where it is used (the learning modules take a second to load).
"""

__all__: list[str] = []  # the modules are the API
