"""The effects' state as a markdown table (ARCHITECTURE.md embeds it; a test checks
that the embedded copy matches): per registered effect, its runtime class and the
columns of each block its ``state()`` returns for its example scene.

    python -m ase_lsm.state_table
"""
from .effects.base import Effect

BEGIN = "<!-- state table: python -m ase_lsm.state_table -->"
END = "<!-- end of state table -->"


def state_table():
    from .calculator import LatticeSolid
    rows = [BEGIN,
            "| effect | kind | runtime | global | bond (id_i, id_j) | pair (lo, hi) "
            "| particle (id) |",
            "|---|---|---|---|---|---|---|"]
    for name, cls in sorted(Effect.registry.items()):
        if not cls.__module__.startswith("ase_lsm."):
            continue
        try:
            atoms, effects = cls.example()
        except NotImplementedError:
            continue
        atoms.calc = LatticeSolid(effects)
        atoms.get_forces()
        rt = atoms.calc.runtimes[0]
        st = rt.state()

        def cols(kind, keys=()):
            blk = st.get(kind)
            if blk is None:
                return "-"
            return ", ".join(f"`{c}`" for c in blk if c not in keys) or "-"
        rows.append(f"| {name} | {cls.kind} | `{type(rt).__name__}` | {cols('global')} "
                    f"| {cols('bond', ('id_i', 'id_j'))} | {cols('pair', ('lo', 'hi'))} "
                    f"| {cols('particle', ('id',))} |")
    rows.append(END)
    return "\n".join(rows)


if __name__ == "__main__":
    print(state_table())
