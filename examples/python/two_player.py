"""A two-player game written in Python, planned by grove: `python examples/python/two_player.py`.

Tic-tac-toe in NumPy as a batched environment: `step(states, actions)`, `legal_actions(states)`,
`zero_sum = True` (every value from the view of the player to move; grove backs up with
discount -1 per move). The state is the 9 cells (+1 for the player to move, -1 for the other),
so it is always the mover's view. Two searches of 3,000 simulations (UCT, random rollouts'
worth of exploration from uniform priors) play each other from the empty board: perfect play
draws, and so must they.
"""

import numpy as np

import grove

LINES = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8], [0, 3, 6], [1, 4, 7], [2, 5, 8], [0, 4, 8], [2, 4, 6]])


class TicTacToe:
    state_size, num_actions, zero_sum, name = 9, 9, True, "tictactoe-numpy"

    def step(self, states, actions):
        board = states.copy()
        board[np.arange(len(actions)), actions] = 1.0  # the mover's mark
        won = (board[:, LINES] == 1.0).all(axis=2).any(axis=1)
        full = (board != 0).all(axis=1)
        done = won | full
        # Flip the view: the next player to move sees its own marks as +1.
        return -board, won.astype(np.float32), done

    def legal_actions(self, states):
        return states == 0


def main():
    game = TicTacToe()
    planner = grove.Planner(game, preset="uct", trees=1, simulations=3000, seed=1)
    board = np.zeros((1, 9), np.float32)
    moves, reward, done = [], 0.0, False
    while not done:
        a = int(planner.plan(board).action[0])
        moves.append(a)
        board, r, term = game.step(board, np.array([a]))
        reward, done = float(r[0]), bool(term[0])
    result = "a draw" if reward == 0 else f"a win for player {1 + (len(moves) - 1) % 2}"
    print(f"moves {moves}: {result}")
    assert reward == 0, "perfect play draws"


if __name__ == "__main__":
    main()
