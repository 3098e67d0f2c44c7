"""The speech perceptual agent: a real decoder (pocketsphinx) on real recordings of people and on espeak-ng's
synthetic speech, and the confirmation dialogue through a real group (Zenoh, spawned agents). No mocks.

Cheap on purpose: a few utterances, one group for the module (speech + goal agents)."""

from __future__ import annotations

import io
import subprocess
import sys
import time
import wave
from pathlib import Path

import numpy as np
import pytest

from isac_arch.bench.speech import REAL_RECORDINGS, TESTDATA, add_noise, real_recordings, synthesise
from isac_arch.messages import AudioChunk, NdArray, TextCommand
from isac_arch.speech.audio import AudioError, read_wav, wav_bytes, wav_chunks
from isac_arch.speech.grammar import answer_of, build_grammar, to_command_text, to_spoken
from isac_arch.speech.vad import UtteranceCutter


def _lexicon():
    import tomllib

    from isac_arch.config import DEFAULT_CONFIG
    from isac_arch.skills import discover_skills, merged_lexicon

    return merged_lexicon(tomllib.loads(Path(DEFAULT_CONFIG).read_text())["lexicon"], discover_skills())


# -- grammar, sound, VAD: no decoder ---------------------------------------------------------------------
def test_grammar_hears_every_skills_words_and_a_new_one():
    lex = _lexicon()
    g = build_grammar(lex, lambda w: True)
    for w in ("write", "six", "ten", "wave", "hello", "please", "isac", "yes", "no", "millimetres", "slowly"):
        assert w in g.words, w
    assert "writing" in g.skills and "gesture" in g.skills
    # a skill installed tomorrow: its words are in the grammar with no step of its own
    lex2 = {**lex, "count": [{"category": "action", "entry": "count", "skill": "counting"}],
            "sheep": [{"category": "object", "entry": "sheep", "skill": "counting"}]}
    g2 = build_grammar(lex2, lambda w: w != "sheep")
    assert "count" in g2.words and g2.unheard == {"sheep": "counting"}
    assert "<counting>" not in g2.jsgf  # an action with no object it can hear is left out, not half there
    assert to_command_text("write six thirty millimetres tall") == "write six 30 millimetres tall"
    assert to_command_text("draw two and five twenty five millimetres") == "draw two and five 25 millimetres"
    assert to_command_text("write ten and three centimetres") == "write ten and 3 centimetres"
    assert (answer_of("Yes."), answer_of("nope"), answer_of("yes write six")) == (True, False, None)
    # the letters skill's free word: heard spelled after a word of its own ("word", "letter", a case), so a
    # weak "the" cannot turn "write nine" into "write the i a"
    assert "letters" in g.skills and "<letters_spelled>" in g.jsgf and "capital" in g.words
    assert to_command_text("write the word c a t and six") == "write the word cat and six"
    assert to_spoken("write six 25 millimetres") == "write six twenty five millimetres"


def test_grammar_hears_the_numbers_a_phrase_reader_reads():
    from isac_arch.speech.grammar import NUMBER_PROBES, reads_numbers

    lex = _lexicon()
    g = build_grammar(lex, lambda w: True)
    # the writing skill's phrase reader reads numbers said in words: its clause takes them, and its cue words
    assert "<spoken_number>" in g.jsgf and {"hundred", "thousand", "twelve", "number", "digit"} <= g.words
    writing = next(line for line in g.jsgf.splitlines() if line.startswith("<writing> ="))
    assert "<spoken_number>" in writing
    # a reader that reads no number in words adds none (nor its words)
    assert not reads_numbers(lambda words: None) and not reads_numbers(lambda words: ("1", 1))
    no_phrase = {w: ms for w, ms in lex.items() if w != ""}
    assert "<spoken_number>" not in build_grammar(no_phrase, lambda w: True).jsgf
    assert set(NUMBER_PROBES) >= {"twelve", "one hundred and five", "two thousand and twenty six"}


def test_the_question_says_what_a_yes_would_do():
    from isac_arch.agents.goal import said_as
    from isac_arch.language import parse_command

    lex = _lexicon()

    def asked(text):
        return said_as([g.to_dict() for g in parse_command(text, lex)], lex, text)

    # issue 27: clean "write four" was heard "draw lower a", and a yes wrote a letter: the question says so now
    assert asked("draw lower a") == "draw the letter a, lower case"
    assert asked("write four") == "write the number 4"
    assert asked("write one hundred and five") == "write the number 105"
    assert asked("write four and two slowly") == "write the numbers 4 and 2, slowly"
    assert asked("write the word cat and six 30 mm tall") == ("write the word cat, 30 mm tall and write the number 6, "
                                                              "30 mm tall")
    assert asked("wave hello") == "wave hello"  # a verb of one skill: nothing to tell apart


def test_wav_any_rate_and_stream_chunks_agree(tmp_path):
    t = np.arange(22050) / 22050.0
    x = (8000 * np.sin(2 * np.pi * 440 * t)).astype(np.int16)
    p = tmp_path / "a.wav"
    with wave.open(str(p), "wb") as w:  # stereo, 22.05 kHz
        w.setnchannels(2), w.setsampwidth(2), w.setframerate(22050)
        w.writeframes(np.c_[x, x].tobytes())
    a = read_wav(p)
    b = np.concatenate(list(wav_chunks(p, chunk_s=0.07)))
    assert len(a) == 16000 and len(b) == 16000
    assert np.abs(a.astype(int) - b).max() <= 1  # streamed in pieces, resampled the same
    spec = np.abs(np.fft.rfft(a.astype(float)))
    assert abs(np.argmax(spec) * 16000 / len(a) - 440) < 2
    (tmp_path / "no.wav").write_text("not a wav")
    with pytest.raises(AudioError, match="not a PCM WAV"):
        read_wav(tmp_path / "no.wav")
    with pytest.raises(AudioError, match="no such file"):
        read_wav(tmp_path / "missing.wav")


def test_vad_cuts_two_utterances_from_a_noisy_stream():
    rng = np.random.default_rng(0)
    one, two = synthesise("please write six", "en-us", 170, 50), synthesise("draw seven", "en-gb", 130, 50)
    x = np.r_[add_noise(one, None, rng), add_noise(two, None, rng)].astype(float)
    x += rng.normal(0, np.sqrt(np.mean(one.astype(float) ** 2) / 10), len(x))  # about 10 dB
    cut = UtteranceCutter()
    got = []
    for i in range(0, len(x), 1600):
        got += cut.push(np.clip(x[i:i + 1600], -32768, 32767).astype(np.int16))
    got += cut.end()
    assert len(got) == 2, [(u.start_s, u.end_s) for u in got]
    assert got[0].end_s < got[1].start_s and not any(u.truncated for u in got)
    assert 5.0 < got[0].snr_db < 25.0
    # with drafts (the speech agent's): each utterance is given out 0.2 s into its hangover first, as far as
    # it has come, then as it ends; where no speech came between, the two end at the same place
    cut, drafted = UtteranceCutter(draft_s=0.2), []
    for i in range(0, len(x), 1600):
        drafted += cut.push(np.clip(x[i:i + 1600], -32768, 32767).astype(np.int16))
    drafted += cut.end()
    finals = [u for u in drafted if not u.draft]
    assert [(u.start_s, u.end_s) for u in finals] == [(u.start_s, u.end_s) for u in got]
    for f in finals:
        d = [u for u in drafted if u.draft and u.start_s == f.start_s]
        assert d and d[-1].end_s == f.end_s and d[-1].closed_s < f.closed_s and len(d[-1].pcm) < len(f.pcm)


# -- the decoder ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def recogniser():
    from isac_arch.agents.speech import goals_meaning
    from isac_arch.speech.decoder import Recogniser

    lex = _lexicon()
    return Recogniser(lex, meaning=goals_meaning(lex))


def test_real_recordings_of_people_are_read_right():
    if not (TESTDATA / REAL_RECORDINGS[0][0]).exists():
        pytest.skip("pocketsphinx-testdata is not installed (make setup installs it)")
    from isac_arch.speech.decoder import Recogniser

    for f, said, pcm, jsgf in real_recordings()[:3]:  # "go forward ten meters", a digit string, a card
        rec = Recogniser({}, jsgf=jsgf, meaning=lambda t: t)
        cut = UtteranceCutter()
        us = cut.push(pcm) + cut.end()
        assert len(us) == 1, f
        assert rec.recognise(us[0].pcm, us[0].snr_db).words == said, f


def test_synthetic_commands_decode_to_what_the_parser_takes(recogniser):
    rng = np.random.default_rng(1)
    pcm = add_noise(synthesise("write three thirty millimetres tall", "en-us", 170, 50), 20.0, rng)
    r = recogniser.recognise(pcm, 20.0)
    assert r.text == "write three 30 millimetres tall" and 0.0 <= r.confidence <= 1.0, (r.words, r.confidence)
    assert set(r.features) >= {"mean_cost", "agree", "snr_db"}
    # a letter of the letters skill, by voice
    r = recogniser.recognise(add_noise(synthesise("write capital a", "en-us", 170, 50), 20.0, rng), 20.0)
    assert r.text == "write capital a", r.words
    # noise alone is no command: nothing, or nothing the parser takes, and never a confident one
    noise = rng.normal(0, 3000, 32000).astype(np.int16)
    r = recogniser.recognise(noise, 0.0)
    assert r.confidence < 0.5, (r.words, r.confidence)


def test_the_third_listener_disagrees_with_a_confident_miss(recogniser):
    """Issue 27: the most confident wrong hypothesis of dev seed 11's clean commands ("write ten and ten" heard
    as "write ten and two" by both first listeners, confidence 0.96 before the third listener's feature): the
    third listener (warp 0.9) hears what was said, so its agreement, a feature of the confidence, is 0; on a
    right hypothesis of the same words (another voice) it is 1."""
    miss = recogniser.recognise(add_noise(synthesise("write ten and ten", "en-us+m3", 170, 50), None, None),
                                float("inf"))
    assert miss.text == "write ten and two" and miss.features["agree"] == 1.0, miss.words
    assert miss.features["agree_third"] == 0.0
    right = recogniser.recognise(add_noise(synthesise("write ten and ten", "en-us", 130, 30), None, None),
                                 float("inf"))
    assert right.text == "write ten and ten" and right.features["agree_third"] == 1.0, right.words
    assert right.confidence > miss.confidence


def test_the_fourth_listener_disagrees_with_a_miss_the_others_share(recogniser):
    """Issue 27: dev seed 12's most confident miss, en-us+f4's clean "please write five" heard "please write nine"
    by the first three listeners alike (0.981 with three listeners: it would have been written unasked). The
    fourth listener (warp 1.25) hears "five", so its agreement, a feature of the confidence, is 0, and the
    confidence falls under the goal agent's threshold (0.975). Decoded twice: a fresh decoder's first utterance is
    decoded otherwise than later ones (here the fourth heard "nine" too the first time), and the agent's
    decoders hear many."""
    pcm = add_noise(synthesise("please write five", "en-us+f4", 170, 30), None, None)
    recogniser.recognise(pcm, float("inf"))
    r = recogniser.recognise(pcm, float("inf"))
    assert r.text == "please write nine", r.words
    assert (r.features["agree"], r.features["agree_third"], r.features["agree_fourth"]) == (1.0, 1.0, 0.0)
    assert r.confidence < 0.975, r.confidence


def test_numbers_said_in_words_are_heard_as_the_number(recogniser):
    """Issue 27: "write twelve", "one hundred and five", "the number twelve", "two thousand and twenty six" are
    heard, and understood as the number the writing skill writes (clean espeak-ng, two voices)."""
    for said, digits in [("write twelve", "12"), ("write one hundred and five", "105"),
                         ("write the number twelve", "12"), ("write two thousand and twenty six", "2026")]:
        for voice in ("en-us", "en-us+m3"):
            pcm = add_noise(synthesise(said, voice, 170, 50), None, None)
            r = recogniser.recognise(pcm, float("inf"))
            assert [g[1:3] for g in recogniser.meaning(r.text)] == [("write", digits)], (said, voice, r.words)


def test_clean_synthetic_speech_is_heard(recogniser):
    """Issue 27: espeak-ng's clean output (no noise: exact zeros around the words and spectral valleys no
    recording has) was heard as an answer or another skill's command ("write four" as "cancel", "draw lower a")."""
    rng = np.random.default_rng(7)
    for said, voice, rate in [("write four", "en", 175), ("write four", "en-us", 175), ("write six", "en", 175),
                              ("write nine", "en-us+f4", 175), ("draw one", "en-us", 170)]:
        pcm = add_noise(synthesise(said, voice, rate, 50), None, rng)  # digital silence around, no noise
        r = recogniser.recognise(pcm, float("inf"))
        assert recogniser.meaning(r.text) == recogniser.meaning(said), (said, voice, r.words, r.confidence)
        assert r.features["snr_db"] <= 31.0  # heard as no cleaner than the floor, not as 118 dB
    # the fourth ("do loop", 0.96) is still misheard ("seven" as "three and one", the commonest miss at
    # 20 dB too), but not confidently: the goal agent asks
    r = recogniser.recognise(add_noise(synthesise("please write seven", "en-us+m3", 150, 50), None, rng),
                             float("inf"))
    assert recogniser.meaning(r.text) == recogniser.meaning("please write seven") or r.confidence < 0.97, r.words


# -- through a group -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def group(tmp_path_factory):
    from isac_arch.testing import running_group

    # confirm_below 1: every spoken command is asked about, so the dialogue runs whatever the confidence
    with running_group(tmp_path_factory.mktemp("speech"), agents=["goal", "speech"],
                       overrides={"agents.goal.params.confirm_below": 1.0}) as g:
        for name in ("confirm", "heard", "response", "goal"):  # subscribed before anything is said
            g.listen(f"event/{name}")
        yield g


def _send(g, pcm, rid):
    from isac_arch.cli.speech import chunks_of, send_audio

    send_audio(g.bb, chunks_of(pcm), stream=rid, request_id=rid)


def _event(g, name, rid, timeout=30):
    return g.wait_event(name, timeout, lambda m: m.payload.request_id == rid)


def test_say_audio_asks_and_a_typed_yes_publishes_the_goal(group, tmp_path):
    rng = np.random.default_rng(2)
    wav = tmp_path / "six.wav"
    wav.write_bytes(wav_bytes(add_noise(synthesise("please write six", "en-us", 170, 50), 20.0, rng)))
    confirms, goals = group.listen("event/confirm"), group.listen("event/goal")
    proc = subprocess.Popen([sys.executable, "-m", "isac_arch.cli.main", "say", "--audio", str(wav), "--timeout",
                             "60", "--config", str(group.config_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        q = group.wait_for(lambda m: True, 60, inbox=confirms)
        rid = q.payload.request_id
        assert q.payload.data["question"].startswith("Did you say: ") and rid
        # nothing moves while it waits: no goal
        with pytest.raises(TimeoutError):
            group.wait_for(lambda m: m.payload.request_id == rid, 0.5, inbox=goals)
        yes = group.cli("say", "yes", "--timeout", "30")
        assert "confirmed" in yes.stdout, yes.stdout
        goal = group.wait_for(lambda m: m.payload.request_id == rid, 30, inbox=goals)
        assert goal.payload.data["command"] == q.payload.data["command"]
    finally:
        proc.kill()
        out, err = proc.communicate(timeout=30)
    assert "heard: " in out and "Did you say" in out, (out, err)


def test_no_to_every_question_and_nothing_is_done(group):
    rng = np.random.default_rng(3)
    rid = "no-test-1"
    events = group.listen("event/*")
    _send(group, add_noise(synthesise("draw seven", "en-us", 170, 50), 20.0, rng), rid)
    questions, answered = [], []
    while True:  # no to the command, and to each runner-up it asks about after, until it gives up
        m = group.wait_for(lambda m: m.payload.request_id == rid and m.payload.name in ("confirm", "response")
                           or m.payload.request_id in answered and m.payload.name == "response", 60, inbox=events)
        if m.payload.request_id in answered:
            assert m.payload.data["ok"] is True, m.payload.data  # each answer is taken
            continue
        if m.payload.name == "response":
            final = m.payload.data
            break
        questions.append(m.payload.data["question"])
        answered.append(f"ans-{len(questions)}")
        group.inject("percept/text", TextCommand(text="no", request_id=answered[-1]))
    assert final["ok"] is False and "not done" in final["text"], final
    assert 1 <= len(questions) <= 3 and questions[0].startswith("Did you say")
    assert all(x.startswith("Then did you say") for x in questions[1:]), questions
    r = group.cli("say", "yes", "--timeout", "30", check=False)
    assert r.returncode == 1 and "I asked nothing" in r.stdout, r.stdout


def test_listen_to_a_named_pipe(group, tmp_path):
    import os
    import threading

    rng = np.random.default_rng(5)
    fifo = tmp_path / "mic"
    os.mkfifo(fifo)
    sound = wav_bytes(add_noise(synthesise("yes", "en-us", 170, 50), 20.0, rng))

    def speak():  # the other end of the pipe: a recorder writing a WAV stream
        with open(fifo, "wb") as f:
            f.write(sound)

    t = threading.Thread(target=speak, daemon=True)
    t.start()
    r = group.cli("listen", "--wav", str(fifo), timeout=60, check=False)
    t.join(10)
    assert r.returncode == 0, (r.stdout, r.stderr)
    # nothing was asked, so a yes is answered as such, and nothing moves
    assert "heard: yes" in r.stdout and "I asked nothing" in r.stdout, r.stdout


def test_a_spoken_yes_answers_and_bad_sound_is_refused(group):
    rng = np.random.default_rng(4)
    rid = "voice-yes-1"
    _send(group, add_noise(synthesise("write two", "en-us", 170, 50), 20.0, rng), rid)
    q = _event(group, "confirm", rid)
    # the answer by voice: heard as a spoken yes, itself held to the threshold (1 here), so asked again
    _send(group, add_noise(synthesise("yes", "en-us", 170, 50), 20.0, rng), "voice-yes-2")
    heard = _event(group, "heard", "voice-yes-2")
    assert heard.payload.data["text"] == "yes", heard.payload.data
    r = _event(group, "response", "voice-yes-2")
    assert r.payload.data["ok"] is False and "not sure you said 'yes'" in r.payload.data["text"]
    assert q.payload.data["command"]
    # noise only: answered, nothing heard; float samples: an error event, and the agent lives on
    _send(group, rng.normal(0, 50, 16000).astype(np.int16), "noise-1")
    assert _event(group, "response", "noise-1").payload.data["ok"] is False
    errors = group.listen("error/**")
    group.inject("percept/audio", AudioChunk(stream="bad", seq=0, samples=NdArray.from_numpy(np.zeros((2, 3))),
                                             end=True, request_id="bad-1"))
    e = group.wait_for(lambda m: getattr(m.payload, "request_id", None) == "bad-1", 30, inbox=errors)
    assert "integer PCM" in e.payload.message
    bad = group.cli("say", "--audio", str(Path(__file__)), check=False)
    assert bad.returncode == 2 and "not a PCM WAV" in bad.stderr and "Traceback" not in bad.stderr
    assert group.agent("speech")["alive"] and group.agent("speech")["restarts"] == 0



def test_the_agent_answers_while_it_decodes(group):
    # three long commands at once: seconds of decoding queued for the decoder process; the agent's loop
    # still answers (a query between them says they wait), and each is heard in the end
    rng = np.random.default_rng(6)
    pcm = add_noise(synthesise("write one and two and three and four and five and six and seven and eight and nine",
                               "en-us", 130, 50), 20.0, rng)
    rids = [f"busy-{k}" for k in range(3)]
    heard = group.listen("event/heard")
    for rid in rids:
        _send(group, pcm, rid)
    # a query can overtake the audio it follows (order holds per key only): asked again until the decoding shows,
    # each answer itself one given while the agent is busy
    states = []
    for _ in range(600):
        states.append(group.request("speech.query", "state", timeout=30).data)
        if states[-1]["decoding"] >= 1:
            break
        time.sleep(0.05)
    assert states[-1]["decoding"] >= 1, states[-3:]
    got = set()
    while got != set(rids):
        got.add(group.wait_for(lambda m: m.payload.request_id in rids, 60, inbox=heard).payload.request_id)


def test_a_clean_espeak_wav_through_the_group_is_heard_and_asked_as_its_action(group, tmp_path):
    """Issue 27, as a new user found it: ``espeak-ng -w c.wav "write four"`` (22050 Hz, digital silence, no
    noise) sent to the group's speech agent was heard as "cancel". Now it is heard as "write four", and the
    question names what a yes would do."""
    wav = tmp_path / "c.wav"
    subprocess.run(["espeak-ng", "-w", str(wav), "write four"], check=True, timeout=60)
    with wave.open(str(wav)) as w:
        assert w.getframerate() == 22050
    rid = "clean-wav-1"
    _send(group, read_wav(wav), rid)
    heard = _event(group, "heard", rid)
    assert heard.payload.data["ok"] and heard.payload.data["text"] == "write four", heard.payload.data
    q = _event(group, "confirm", rid)  # confirm_below is 1 here: everything is asked about
    assert q.payload.data["question"] == "Did you say: write the number 4?", q.payload.data
