"""The CLI's 'export-corruptions', 'render' commands. Data on disk: export a protocol's
corrupted query sets, render a synthetic world."""

from __future__ import annotations

import argparse
from pathlib import Path

from vprbench.cli.common import Builders, load
from vprbench.errors import UsageError


def add(cli: Builders) -> None:
    command, overrides = cli.command, cli.overrides
    p = command(
        "export-corruptions",
        "write a protocol's perturbed query sets as PNG + sha256",
        "vprbench export-corruptions protocols/vprc.yaml --out /tmp/vprc-export",
    )
    p.add_argument("protocol", nargs="?", help="protocol YAML file (e.g. protocols/vprc.yaml)")
    p.add_argument("--out", help="output folder")
    p.add_argument("--cache", help="render/image cache folder (default: outputs.dir/cache)")
    p.add_argument("--verify", metavar="DIR", help="check an export against its manifest")
    overrides(p)
    p.set_defaults(func=_cmd_export_corruptions)

    p = command(
        "render",
        "write a synthetic environment to disk (COLD layout)",
        "vprbench render synth-office-a --out /tmp/office --preview --set height=64",
    )
    p.add_argument("environment", help="synthetic environment name (see 'vprbench list')")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--preview", action="store_true", help="also write a contact sheet and floor plan"
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="PARAM=VALUE", help="world parameter"
    )
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=_cmd_render)


def _cmd_export_corruptions(args: argparse.Namespace) -> int:
    from vprbench.suite.export import export_corruptions, verify_export

    if args.verify:
        bad = verify_export(Path(args.verify))
        if bad:
            raise UsageError(
                f"{Path(args.verify) / 'manifest.json'}: {len(bad)} file(s) do not match their "
                f"sha256, first {bad[0]}"
            )
        print(f"ok: {args.verify}: every file matches the manifest")
        return 0
    if not args.protocol or not args.out:
        raise UsageError("export-corruptions: give PROTOCOL and --out (or --verify DIR)")
    protocol = load(args)
    cache = Path(args.cache) if args.cache else Path(protocol.outputs.dir) / "cache"
    manifest = export_corruptions(protocol, Path(args.out), cache, str(args.protocol))
    print(f"wrote {len(manifest['files'])} images and {Path(args.out) / 'manifest.json'}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from vprbench.data.synthetic import world_params
    from vprbench.protocol import apply_overrides
    from vprbench.world import get_world
    from vprbench.world.export import write_cold_layout, write_preview

    params = world_params(apply_overrides({}, args.set, "--set"))
    world = get_world(args.environment, params)
    out = Path(args.out)
    from vprbench.runlog import show_progress

    root = write_cold_layout(world, out, progress=show_progress(not args.no_progress))
    print(f"wrote {len(world.records())} panoramas of {world.name} in the COLD layout under {root}")
    if args.preview:
        for path in write_preview(world, out):
            print(f"preview: {path}")
    return 0
