"""The ``cartpipe`` command line.

Exit codes: 0 success; 1 internal error (a bug: please report it); 2 bad user input
(pipeline, files, parameters), with one message naming the file, step and line.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import traceback
from pathlib import Path

import cartpipe
from cartpipe.errors import UserError

EXIT_OK, EXIT_INTERNAL, EXIT_USER = 0, 1, 2


def _registry(args):
    from cartpipe.registry import default_registry

    return default_registry(args.kernels or ())


def cmd_run(args):
    from cartpipe.bindings import bind_inputs
    from cartpipe.check import parse_overrides
    from cartpipe.executor import RESULT_FILE, run_pipeline
    from cartpipe.pipeline import load_pipeline
    from cartpipe.terminal import format_results

    if args.help or not args.pipeline:
        return _run_help(args)
    pipeline = load_pipeline(args.pipeline)
    registry = _registry(args)
    bindings = bind_inputs(pipeline, args.inputs)
    document = run_pipeline(pipeline, registry, bindings, parse_overrides(args.set),
                            out_dir=Path(args.out) if args.out else None, quiet=args.quiet or args.json)
    if args.json:
        json.dump(document, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_results(document))
        if args.out:
            print(f"\nwritten: {Path(args.out) / RESULT_FILE}")
    return EXIT_OK


def _run_help(args):
    """``cartpipe run --help``; with a pipeline, that pipeline's inputs, params (units, defaults) and results."""
    if not args.pipeline:
        if not args.help:
            args.parser.error("give a pipeline: a built-in name (`cartpipe pipelines` lists them) or a YAML file")
        args.parser.print_help()
        return EXIT_OK
    from cartpipe.catalog import pipeline_help
    from cartpipe.pipeline import load_pipeline

    print(pipeline_help(load_pipeline(args.pipeline), _registry(args)))
    print("\noptions:\n" + args.parser.format_help().split("options:\n", 1)[-1], end="")
    return EXIT_OK


def cmd_validate(args):
    from cartpipe.check import check, parse_overrides
    from cartpipe.pipeline import load_pipeline

    pipeline = load_pipeline(args.pipeline)
    result = check(pipeline, _registry(args), parse_overrides(args.set))
    if result.errors:
        for error in result.errors:
            print(f"cartpipe: error: {error}", file=sys.stderr)
        return EXIT_USER
    print(f"{args.pipeline}: ok ({len(pipeline.steps)} steps; inputs: "
          f"{', '.join(d.name for d in pipeline.inputs) or 'none'})")
    return EXIT_OK


def cmd_kernels(args):
    registry = _registry(args)
    if args.name:
        print(registry.get(args.name).help_text())
        return EXIT_OK
    specs = list(registry)
    width = max(len(s.name) for s in specs)
    for spec in specs:
        print(f"{spec.name:<{width}}  {spec.signature()}")
        print(f"{'':<{width}}  {spec.summary}")
    return EXIT_OK


def build_parser(selected=None):
    """The argument parser; with ``selected``, only that command's module is imported (all when None)."""
    parser = argparse.ArgumentParser(prog="cartpipe", description="Measure articular cartilage from surface scans.")
    parser.add_argument("--version", action="version", version=f"cartpipe {cartpipe.__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for every error")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add_kernel_dirs(sub):
        sub.add_argument("--kernels", action="append", metavar="DIR",
                         help="also load kernels from the .py files in DIR (repeatable)")

    # -h is handled by cmd_run, so that `run PIPELINE --help` can describe that pipeline.
    run = commands.add_parser("run", help="run a pipeline on input meshes", add_help=False)
    run.add_argument("-h", "--help", action="store_true", help="show this help; after PIPELINE, that pipeline's "
                     "inputs and params")
    run.add_argument("pipeline", nargs="?", help="a built-in pipeline's name (`cartpipe pipelines`) or a YAML file")
    run.add_argument("inputs", nargs="*", metavar="INPUT",
                     help="input files in declared order, NAME=PATH, or one specimen folder")
    run.add_argument("--out", metavar="DIR", help="write results.json and saved meshes here")
    run.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a pipeline param")
    run.add_argument("--json", action="store_true", help="print the result document as JSON on stdout")
    run.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_kernel_dirs(run)
    run.set_defaults(handler=cmd_run, parser=run)

    validate = commands.add_parser("validate", help="check a pipeline without running it")
    validate.add_argument("pipeline")
    validate.add_argument("--set", action="append", metavar="NAME=VALUE")
    add_kernel_dirs(validate)
    validate.set_defaults(handler=cmd_validate)

    kernels = commands.add_parser("kernels", help="list kernels, or show one kernel's documentation")
    kernels.add_argument("name", nargs="?")
    add_kernel_dirs(kernels)
    kernels.set_defaults(handler=cmd_kernels)

    for command, module_name, summary in _MODULE_COMMANDS:
        if selected not in (None, command):
            # Listed in `cartpipe --help`, never parsed: argparse only parses the chosen command.
            commands.add_parser(command, help=summary)
            continue
        module = importlib.import_module(module_name)
        sub = commands.add_parser(command, help=summary, description=module.__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
        module.configure_parser(sub)
        sub.set_defaults(handler=module.run)
    return parser


# Commands that live next to the code they drive; each module provides
# configure_parser(parser) and run(args) -> exit code. Only the module of the command
# given is imported, so that `cartpipe --version` or `cartpipe kernels` loads none of them.
_MODULE_COMMANDS = [
    ("pipelines", "cartpipe.catalog", "list the built-in pipelines, show one, or copy one to edit"),
    ("batch", "cartpipe.batch", "run a pipeline over every specimen folder (parallel, resumable)"),
    ("synth", "cartpipe.apps.synth", "write a synthetic specimen with analytic ground truth"),
    ("inspect", "cartpipe.apps.inspect", "report what is wrong with a mesh file (topology, duplicates, units)"),
    ("precision", "cartpipe.apps.precision", "accuracy and precision of a scanner and pipeline (Ateshian et al. 1991)"),
]


def _command_in(argv):
    """The command word of ``argv``: its first item that is not an option ("" when there is none)."""
    return next((item for item in argv if not item.startswith("-")), "")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_in(argv))
    # Files after `--` are inputs even if they start with '-': argparse drops a `--` that
    # follows an option such as --quiet and then refuses the files as unknown options.
    args, extra = parser.parse_known_args(argv)
    tail = argv[argv.index("--") + 1:] if "--" in argv else []
    extra = [a for a in extra if a != "--"]
    if extra:
        target = next((getattr(args, n) for n in ("inputs", "meshes") if isinstance(getattr(args, n, None), list)), None)
        if target is None or extra != tail[len(tail) - len(extra):]:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        target.extend(extra)
    try:
        return args.handler(args)
    except UserError as exc:
        if args.debug:
            traceback.print_exc()
        print(f"cartpipe: error: {exc}", file=sys.stderr)
        return EXIT_USER
    except BrokenPipeError:  # output piped into `head` and closed early
        sys.stderr.close()
        return EXIT_OK
    except KeyboardInterrupt:
        print("cartpipe: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            traceback.print_exc()
        print(f"cartpipe: internal error: {type(exc).__name__}: {exc} "
              "(a bug in cartpipe or a kernel: rerun with --debug and report the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
