"""A process that starts like a node and never joins the graph (a hung node, for tests)."""
import time

if __name__ == "__main__":
    time.sleep(120)
