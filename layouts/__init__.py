"""The built-in layout files, shipped inside the wheel as ``benchmark.layout_files``."""
