"""The live server's database writes: write sets, the writer (group commit) and its
committing side in a process or thread."""
