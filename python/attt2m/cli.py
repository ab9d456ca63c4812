"""The one `attt2m` console script: each subcommand lives in its own module and exposes
`main(argv: list[str]) -> int | None`. Modules are imported lazily so `attt2m generate`
does not pay for torch when it is not needed."""
from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "corpus": ("attt2m.corpus.cli", "build the built-in text-motion corpus: attt2m corpus build --out DIR"),
    "viz": ("attt2m.motion.viz", "draw a motion file as a PNG contact sheet"),
    "text-cache": ("attt2m.data.text", "cache MiniLM word/sentence features for a dataset's captions"),
    "train": ("attt2m.training.cli", "train a stage: attt2m train vq|gpt"),
    "weights": ("attt2m.training.weights", "keep a run's weights in the repository: attt2m weights pack|restore"),
    "recipe": ("attt2m.training.recipe", "run a chain of runs written as data: attt2m recipe run recipes/shipped.toml"),
    "generate": ("attt2m.runtime.generate", "generate a motion from a prompt"),
    "evaluate": ("attt2m.evaluation.evaluate", "FID, R-precision, MM-Dist, Diversity, MultiModality"),
    "export": ("attt2m.export.run", "export trained checkpoints to ONNX + manifest"),
}


def usage() -> str:
    lines = ["usage: attt2m COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<11} {help_}" for name, (_, help_) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"attt2m: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    try:
        rc = module.main(rest)
    except KeyboardInterrupt:
        print("attt2m: interrupted", file=sys.stderr)
        return 130
    except (OSError, ValueError) as e:  # bad input (missing file, corrupt data, bad field): one line, no traceback
        print(f"attt2m {name}: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
