"""``python -m jaxgrasp.model.description``: regenerate ur10e.urdf and ur10e.xml."""

from jaxgrasp.model.description.generate import write_files

for _path in write_files():
    print(f"wrote {_path}")
