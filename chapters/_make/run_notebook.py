"""Execute the notebook with nbclient (env as in the tests), then clear unchecked outputs."""
import os, sys, time
import nbformat
from nbclient import NotebookClient
path = sys.argv[1]
os.environ.setdefault("MANIPULATION_SHORT", "1")
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
nb = nbformat.read(path, 4)
t = time.time()
NotebookClient(nb, timeout=600, kernel_name="python3",
               resources={"metadata": {"path": os.path.dirname(os.path.abspath(path))}}).execute()
print(f"executed in {time.time() - t:.1f} s")
keep = "--keep" in sys.argv
for cell in nb.cells:
    cell.metadata.pop("execution", None)
    if cell.cell_type != "code":
        continue
    if keep:
        continue
    if cell.source.startswith("# NBVAL_CHECK_OUTPUT"):
        merged = []
        for o in cell.outputs:  # one stream output per name, as nbval compares them
            if merged and o.output_type == "stream" and merged[-1].output_type == "stream" \
                    and merged[-1].name == o.name:
                merged[-1].text += o.text
            else:
                merged.append(o)
        cell.outputs = merged
        continue
    cell.outputs = []
    cell.execution_count = None
nb.metadata["language_info"] = {"name": "python"}
out = sys.argv[sys.argv.index("--out") + 1] if "--out" in sys.argv else path
nbformat.write(nb, out)
