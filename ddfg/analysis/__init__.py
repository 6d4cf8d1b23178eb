"""Reading runs: learning curves (plot), ours over the paper's curves (compare), the
paper's table (report), an episode with its factor graphs (render)."""
