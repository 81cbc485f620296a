"""Command line: ``python -m pipeline <command> [hydra overrides...]``.

    run STAGE [k=v ...]   run one stage (inputs it lacks are produced first)
    all [k=v ...]         every stage, in dependency order
    show [STAGE] [k=v]    list published versions (and the version the config resolves to)
    verify [k=v ...]      re-hash every artifact; exit 1 naming each corrupted/missing file
    stages                list the stages (name, inputs, description)
"""
from __future__ import annotations

import sys


def _split(argv):
    names = [a for a in argv if "=" not in a]
    overrides = [a for a in argv if "=" in a]
    return names, overrides


def os_error_line(e: OSError, overrides: list[str]) -> str:
    """One line naming the path and what to do, instead of a raw OS traceback."""
    import errno

    where = e.filename or "the artifact store"
    store = next((o.split("=", 1)[1] for o in overrides if o.startswith("paths.artifacts=")), None)
    hint = {errno.ENOSPC: "free some space or point paths.artifacts at a larger disk",
            errno.EDQUOT: "free some space or point paths.artifacts at a larger disk",
            errno.EROFS: "point paths.artifacts at a writable folder",
            errno.EACCES: "point paths.artifacts at a folder you can write",
            errno.EPERM: "point paths.artifacts at a folder you can write",
            errno.ENOTDIR: "a parent of this path is a file: point paths.artifacts at a folder",
            errno.EEXIST: "a file is in the way: point paths.artifacts at a folder"}.get(
        e.errno, "check paths.artifacts and the file system")
    return f"{where}: {e.strerror or e}; {hint}" + (f" (paths.artifacts={store})" if store else "")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(__doc__)
        return 0
    cmd, rest = argv[0], argv[1:]
    from pipeline import stage as st
    from pipeline.artifacts.store import ArtifactError
    from pipeline.config import ConfigError, compose
    from pipeline.parallel import StageFailure

    names, overrides = _split(rest)
    try:
        if cmd == "stages":
            mods = st.registry()
            for n in st.topological_order(mods):
                s = mods[n].STAGE
                print(f"{n:16s} inputs: {', '.join(s.inputs) or '-':28s} {s.description}")
            return 0
        cfg = compose(overrides)
        if cmd == "run":
            if len(names) != 1:
                raise ConfigError("usage: python -m pipeline run STAGE [key=value ...]")
            art = st.run_by_name(names[0], cfg)
            if art is not None:
                print(art.path)
        elif cmd == "all":
            for art in st.run_all(cfg):
                print(art.path)
        elif cmd == "show":
            store = st.store_of(cfg)
            mods = st.registry()
            shown = names or [n for n in st.topological_order(mods)]
            for n in shown:
                if n not in mods:
                    raise ConfigError(f"unknown stage {n!r}; stages: {sorted(mods)}")
                want = st.version_of(n, cfg, mods)
                latest = store.latest(n)
                print(f"{n}: (config resolves to {want}{', published' if store.exists(n, want) else ', not built'})")
                for a in store.versions(n):
                    rows = sum(a.manifest.get("row_counts", {}).values())
                    tag = " LATEST" if a.version == latest else ""
                    print(f"  {a.version}  {a.manifest['created_at'][:19]}  rows={rows}  "
                          f"git={str(a.manifest['git'].get('commit'))[:8]}{'+dirty' if a.manifest['git'].get('dirty') else ''}{tag}")
            for why in store.broken.values():
                print(f"warning: skipped {why}", file=sys.stderr)
        elif cmd == "verify":
            store = st.store_of(cfg)
            problems = st.verify_store(store)  # (an absent store is an error, not "0 OK")
            n = sum(len(store.versions(s)) for s in store.stages())
            if problems:
                for p in problems:
                    print(f"CORRUPT {p}")
                print(f"verify: {len(problems)} problem(s) in {n} artifact(s) under {store.root}")
                return 1
            print(f"verify: {n} artifact(s) under {store.root} OK")
        else:
            raise ConfigError(f"unknown command {cmd!r}; commands: run, all, show, verify, stages")
    except (ConfigError, ArtifactError, StageFailure) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # read-only store, a file where a folder should be, a full disk, ...
        print(f"error: {os_error_line(e, overrides)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
