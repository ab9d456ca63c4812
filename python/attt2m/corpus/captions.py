"""Captions from labels: a small grammar with synonyms and varied syntax, written in the
HumanML3D text format `caption#word/POS word/POS ...#start#end` (lemmas, universal POS tags).

Every caption names what the checks verify: the action, the side (left / right / both), the
direction, the speed word (slowly / quickly; none = normal pace), the repetitions (once, twice,
three times), and "then" (sequence) or "while" (an arm action over locomotion)."""
from __future__ import annotations

import numpy as np

SUBJECTS = [("a person", "their", "they"), ("someone", "their", "they"), ("a man", "his", "he"),
            ("a woman", "her", "she"), ("the person", "their", "they"), ("a figure", "its", "it")]
SPEED_WORDS = {"slow": ["slowly", "at a slow pace"], "fast": ["quickly", "fast", "rapidly"], "normal": [""]}
REP_WORDS = {1: ["once"], 2: ["twice", "two times"], 3: ["three times", "thrice"]}

# verb lemma -> (3rd person singular, gerund)
VERBS = {
    "wave": ("waves", "waving"), "raise": ("raises", "raising"), "lift": ("lifts", "lifting"),
    "hold": ("holds", "holding"), "extend": ("extends", "extending"), "put": ("puts", "putting"),
    "punch": ("punches", "punching"), "throw": ("throws", "throwing"), "reach": ("reaches", "reaching"),
    "lean": ("leans", "leaning"), "point": ("points", "pointing"), "clap": ("claps", "clapping"),
    "cross": ("crosses", "crossing"), "fold": ("folds", "folding"), "stretch": ("stretches", "stretching"),
    "do": ("does", "doing"), "kick": ("kicks", "kicking"), "bring": ("brings", "bringing"),
    "stand": ("stands", "standing"), "balance": ("balances", "balancing"), "squat": ("squats", "squatting"),
    "jump": ("jumps", "jumping"), "hop": ("hops", "hopping"), "leap": ("leaps", "leaping"),
    "take": ("takes", "taking"), "bow": ("bows", "bowing"), "bend": ("bends", "bending"),
    "sit": ("sits", "sitting"), "turn": ("turns", "turning"), "walk": ("walks", "walking"),
    "step": ("steps", "stepping"), "move": ("moves", "moving"), "jog": ("jogs", "jogging"),
    "run": ("runs", "running"), "sprint": ("sprints", "sprinting"), "spin": ("spins", "spinning"),
    "crawl": ("crawls", "crawling"), "roll": ("rolls", "rolling"), "get": ("gets", "getting"),
    "dance": ("dances", "dancing"), "flip": ("flips", "flipping"), "go": ("goes", "going"),
    "face": ("faces", "facing"),
}
# non-verb words: word -> (lemma, POS)
LEXICON = {
    "a": ("a", "DET"), "the": ("the", "DET"), "both": ("both", "DET"), "his": ("his", "DET"),
    "her": ("her", "DET"), "their": ("their", "DET"), "its": ("its", "DET"), "one": ("one", "NUM"),
    "two": ("two", "NUM"), "three": ("three", "NUM"), "someone": ("someone", "PRON"), "he": ("he", "PRON"),
    "she": ("she", "PRON"), "they": ("they", "PRON"), "it": ("it", "PRON"), "something": ("something", "PRON"),
    "is": ("be", "AUX"), "are": ("be", "AUX"),
    "person": ("person", "NOUN"), "man": ("man", "NOUN"), "woman": ("woman", "NOUN"), "figure": ("figure", "NOUN"),
    "hand": ("hand", "NOUN"), "hands": ("hand", "NOUN"), "arm": ("arm", "NOUN"), "arms": ("arm", "NOUN"),
    "leg": ("leg", "NOUN"), "foot": ("foot", "NOUN"), "knee": ("knee", "NOUN"), "head": ("head", "NOUN"),
    "chest": ("chest", "NOUN"), "side": ("side", "NOUN"), "circle": ("circle", "NOUN"), "place": ("place", "NOUN"),
    "spot": ("spot", "NOUN"), "squat": ("squat", "NOUN"), "jump": ("jump", "NOUN"), "punch": ("punch", "NOUN"),
    "kick": ("kick", "NOUN"), "bow": ("bow", "NOUN"), "seat": ("seat", "NOUN"), "chair": ("chair", "NOUN"),
    "turn": ("turn", "NOUN"), "stretch": ("stretch", "NOUN"), "way": ("way", "NOUN"), "pace": ("pace", "NOUN"),
    "times": ("time", "NOUN"), "waist": ("waist", "NOUN"), "front": ("front", "NOUN"), "fist": ("fist", "NOUN"),
    "backflip": ("backflip", "NOUN"), "cartwheel": ("cartwheel", "NOUN"), "floor": ("floor", "NOUN"),
    "ground": ("ground", "NOUN"), "back": ("back", "ADV"), "stomach": ("stomach", "NOUN"), "dance": ("dance", "NOUN"), "jog": ("jog", "NOUN"),
    "himself": ("himself", "PRON"), "herself": ("herself", "PRON"), "themselves": ("themselves", "PRON"),
    "itself": ("itself", "PRON"),
    "left": ("left", "ADJ"), "right": ("right", "ADJ"), "slow": ("slow", "ADJ"), "other": ("other", "ADJ"),
    "half": ("half", "ADJ"), "high": ("high", "ADV"), "full": ("full", "ADJ"), "spinning": ("spinning", "ADJ"),
    "forward": ("forward", "ADV"), "forwards": ("forward", "ADV"), "backward": ("backward", "ADV"),
    "backwards": ("backward", "ADV"), "sideways": ("sideways", "ADV"), "clockwise": ("clockwise", "ADV"),
    "counterclockwise": ("counterclockwise", "ADV"), "slowly": ("slowly", "ADV"), "quickly": ("quickly", "ADV"),
    "fast": ("fast", "ADV"), "rapidly": ("rapidly", "ADV"), "once": ("once", "ADV"), "twice": ("twice", "ADV"),
    "thrice": ("thrice", "ADV"), "then": ("then", "ADV"), "first": ("first", "ADV"), "up": ("up", "ADV"),
    "down": ("down", "ADV"), "ahead": ("ahead", "ADV"), "straight": ("straight", "ADV"), "around": ("around", "ADV"),
    "out": ("out", "ADP"), "over": ("over", "ADP"), "above": ("above", "ADP"), "in": ("in", "ADP"),
    "with": ("with", "ADP"), "to": ("to", "ADP"), "at": ("at", "ADP"), "across": ("across", "ADP"),
    "on": ("on", "ADP"), "of": ("of", "ADP"), "from": ("from", "ADP"), "while": ("while", "SCONJ"),
    "and": ("and", "CCONJ"), "together": ("together", "ADV"), "again": ("again", "ADV"),
    "off": ("off", "ADP"),
}

SIDED = "{poss} {side}"


def _arm_phrases(a: dict) -> list[str]:
    act, side = a["action"], a.get("side")
    if side == "both":
        return {
            "wave": ["{wave} with both hands", "{wave} both arms", "{raise} both hands and {wave}"],
            "raise_forward": ["{raise} both arms forward", "{lift} both arms in front of {obj}", "{hold} both arms out in front"],
            "raise_sideways": ["{raise} both arms to the side", "{lift} both arms out sideways", "{extend} both arms out to the side"],
            "raise_overhead": ["{raise} both arms above {poss} head", "{lift} both hands over {poss} head", "{put} both hands up high"],
            "clap": ["{clap} {poss} hands", "{clap}", "{clap} {poss} hands together"],
            "cross": ["{cross} {poss} arms", "{fold} {poss} arms across {poss} chest", "{cross} both arms in front of {poss} chest"],
            "stretch": ["{stretch} {poss} arms up", "{stretch} both arms out and up", "{do} a stretch with both arms up"],
        }[act]
    return {
        "wave": ["{wave} with " + SIDED + " hand", "{wave} " + SIDED + " hand", "{raise} " + SIDED + " hand and {wave}"],
        "raise_forward": ["{raise} " + SIDED + " arm forward", "{lift} " + SIDED + " arm in front of {obj}", "{hold} " + SIDED + " arm out in front"],
        "raise_sideways": ["{raise} " + SIDED + " arm to the side", "{lift} " + SIDED + " arm out sideways", "{extend} " + SIDED + " arm out to the side"],
        "raise_overhead": ["{raise} " + SIDED + " arm above {poss} head", "{lift} " + SIDED + " hand over {poss} head", "{put} " + SIDED + " hand up high"],
        "punch": ["{punch} with " + SIDED + " hand", "{throw} a punch with " + SIDED + " arm", "{punch} forward with the {side} fist"],
        "reach": ["{reach} forward with " + SIDED + " hand", "{lean} forward and {reach} out with " + SIDED + " arm", "{reach} out in front with the {side} hand"],
        "point": ["{point} with " + SIDED + " hand", "{point} forward with " + SIDED + " arm", "{point} at something with the {side} hand"],
    }[act]


def _phrases(a: dict) -> list[str]:
    act, side = a["action"], a.get("side")
    cat = a["category"]
    if cat in ("arm", "arms"):
        return _arm_phrases(a)
    if cat == "leg":
        other = {"left": "right", "right": "left"}.get(side, "")
        return {
            "kick_forward": ["{kick} forward with " + SIDED + " leg", "{kick} with " + SIDED + " foot", "{do} a front kick with the {side} leg"],
            "kick_sideways": ["{kick} to the side with " + SIDED + " leg", "{do} a side kick with " + SIDED + " foot", "{kick} " + SIDED + " leg out sideways"],
            "knee_raise": ["{raise} " + SIDED + " knee", "{lift} " + SIDED + " knee up", "{bring} " + SIDED + " knee up high"],
            "stand_on_one_leg": ["{lift} " + SIDED + " foot and {stand} on one leg", "{balance} on {poss} " + other + " leg",
                                 "{stand} on one leg with the {side} foot up"],
        }[act]
    if cat == "body":
        if act == "turn":
            if a["angle"] == "around":
                return ["{turn} around", "{turn} around to face the other way", "{do} a half turn"]
            d = a["angle"]
            return ["{turn} " + d, "{turn} to the " + d, "{turn} to {poss} " + d]
        return {
            "squat": ["{squat}", "{do} a squat", "{squat} down and {stand} back up"],
            "jump_in_place": ["{jump} in place", "{jump} up and down", "{hop} on the spot"],
            "jump_forward": ["{jump} forward", "{leap} forward", "{do} a jump forward"],
            "bow": ["{bow}", "{take} a bow", "{bow} forward"],
            "bend_over": ["{bend} over", "{bend} down at the waist", "{lean} over and {bend} down"],
            "sit_down": ["{sit} down", "{sit} down on a chair", "{take} a seat"],
        }[act]
    if cat == "locomotion":
        verb = {"walk": ["walk"], "jog": ["jog"], "run": ["run"]}[a["gait"]]
        v = "{" + verb[0] + "}"
        if a["path"] == "circle":
            rot = a["turn"]
            return [v + " in a circle " + rot, v + " " + rot + " in a circle", v + " around in a " + rot + " circle"]
        d = a["direction"]
        if d == "forward":
            return [v + " forward", v + " straight ahead", v + " forwards"]
        if d == "backward":
            return [v + " backward", v + " backwards", {"walk": "{step} backward", "jog": "{move} backward at a jog", "run": "{move} backward, running"}[a["gait"]]]
        return [v + " sideways to the " + d, "{step} sideways to the " + d, "{move} sideways to {poss} " + d]
    if cat == "mocap":
        return {
            "backflip": ["{do} a backflip", "{flip} over backwards", "{jump} and {do} a backflip"],
            "cartwheel": ["{do} a cartwheel", "{do} a cartwheel to the side", "{turn} a cartwheel"],
            "crawl": ["{crawl} forward on the floor", "{crawl} on the ground", "{get} down and {crawl} forward"],
            "dance": ["{dance}", "{do} a dance", "{dance} in place"],
            "getup": ["{get} up from the floor", "{stand} up from the ground", "{get} up off the floor"],
            "roll": ["{do} a forward roll", "{roll} forward on the floor", "{roll} over forward"],
            "spin": ["{spin} around", "{turn} around in a full circle", "{do} a spin"],
            "spinkick": ["{do} a spinning kick", "{spin} around and {kick}", "{do} a spinning kick in place"],
        }[act]
    raise ValueError(f"no phrases for label {a!r}")


def _render(template: str, form: int, poss: str, obj: str, side: str | None) -> str:
    """form 0 = 3rd person singular, 1 = gerund."""
    out = []
    for w in template.replace("{poss}", poss).replace("{obj}", obj).replace("{side}", side or "").split():
        if w.startswith("{") and w.endswith("}"):
            w = VERBS[w[1:-1]][form]
        out.append(w)
    return " ".join(out)


def _modifiers(a: dict, rng: np.random.Generator) -> tuple[str, str]:
    speed = rng.choice(SPEED_WORDS[a.get("speed") or "normal"])
    reps = rng.choice(REP_WORDS[a["reps"]]) if a.get("reps") and a.get("show_reps", True) else ""
    return str(speed), str(reps)


def verb_phrase(a: dict, rng: np.random.Generator, form: int, poss: str, obj: str) -> str:
    t = _phrases(a)[rng.integers(len(_phrases(a)))]
    vp = _render(t, form, poss, obj, a.get("side"))
    speed, reps = _modifiers(a, rng)
    parts = [vp, reps]
    if speed:
        if form == 0 and " " not in speed and rng.random() < 0.4:
            return " ".join(p for p in [speed, vp, reps] if p)
        parts.append(speed)
    return " ".join(p for p in parts if p)


def make_captions(labels: dict, rng: np.random.Generator, n: int) -> list[str]:
    """n distinct captions for one motion's labels."""
    acts, comp = labels["actions"], labels["composition"]
    out: list[str] = []
    for _ in range(50 * n):
        subj, poss, pron = SUBJECTS[rng.integers(len(SUBJECTS))]
        obj = {"his": "himself", "her": "herself", "their": "themselves", "its": "itself"}[poss]
        if comp == "single":
            a = acts[0]
            if rng.random() < 0.25:
                c = f"{subj} is {verb_phrase(a, rng, 1, poss, obj)}"
            else:
                c = f"{subj} {verb_phrase(a, rng, 0, poss, obj)}"
        elif comp == "then":
            v1, v2 = verb_phrase(acts[0], rng, 0, poss, obj), verb_phrase(acts[1], rng, 0, poss, obj)
            k = rng.integers(4)
            c = [f"{subj} {v1} and then {v2}", f"{subj} {v1}, then {v2}", f"first {subj} {v1}, then {pron} {v2}",
                 f"{subj} {v1} then {v2}"][k]
            if k == 2 and pron == "they":
                c = c.replace(f"then they {v2}", f"then {v2}")
        elif comp == "while":
            loco, arm = acts
            k = rng.integers(3)
            if k == 0:
                c = f"{subj} {verb_phrase(loco, rng, 0, poss, obj)} while {verb_phrase(arm, rng, 1, poss, obj)}"
            elif k == 1:
                c = f"{subj} {verb_phrase(arm, rng, 0, poss, obj)} while {verb_phrase(loco, rng, 1, poss, obj)}"
            else:
                c = f"while {verb_phrase(loco, rng, 1, poss, obj)}, {subj} {verb_phrase(arm, rng, 0, poss, obj)}"
        else:
            raise ValueError(f"labels: unknown composition {comp!r}")
        c = " ".join(c.split()) + ("." if rng.random() < 0.5 else "")
        if c not in out:
            out.append(c)
        if len(out) == n:
            break
    return out


def tag(caption: str) -> str:
    """'a man waves.' -> 'a/DET man/NOUN wave/VERB' (punctuation dropped)."""
    toks = []
    for w in caption.replace(",", " ").replace(".", " ").split():
        if w in LEXICON and not (w in ("jump", "punch", "kick", "bow", "turn", "stretch", "squat", "dance", "jog") and toks and toks[-1].endswith(("/VERB", "/PRON", "/NOUN"))):
            lemma, pos = LEXICON[w]
        else:
            for lemma, forms in VERBS.items():
                if w == lemma or w in forms:
                    pos = "VERB"
                    break
            else:
                if w in LEXICON:
                    lemma, pos = LEXICON[w]
                else:
                    raise ValueError(f"caption word {w!r} is not in the corpus lexicon (caption {caption!r})")
        toks.append(f"{lemma}/{pos}")
    return " ".join(toks)


def text_lines(captions: list[str]) -> str:
    return "".join(f"{c}#{tag(c)}#0.0#0.0\n" for c in captions)


def timed_lines(captions: list[str], start: float, end: float) -> str:
    """HumanML3D's timed lines `caption#tokens#start#end`: each caption describes the seconds
    [start, end) of the motion alone (attt2m.data.readers makes them an entry of their own)."""
    return "".join(f"{c}#{tag(c)}#{start!r}#{end!r}\n" for c in captions)
