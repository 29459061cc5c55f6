"""One network and a bias schedule for a whole plant family."""
