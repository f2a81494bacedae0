# A hand-made file in the shape of NavGPT's nav_src/agent.py (our own words): the importer reads
# its message constants and the f-strings of the functions below with ast; nothing here runs.

FINAL_ANSWER_ACTION = "Final Answer:"
MISSING_ACTION_AFTER_THOUGHT_ERROR_MESSAGE = "No Action line after the Thought"
MISSING_ACTION_INPUT_AFTER_ACTION_ERROR_MESSAGE = "No Action Input line after the Action"
FINAL_ANSWER_AND_PARSABLE_ACTION_ERROR_MESSAGE = "Both an answer and an action"


class Parser:
    def parse(self, text):
        if not text:
            raise ValueError(f"Unreadable reply: `{text}`")


class NavAgent:
    def get_history(self, obs, angle):
        history = f'{angle}\nAt "{obs["viewpoint"]}" the view is a {obs["obs_summary"]}'
        return history

    def init_trajecotry(self, obs):
        self.agent_executor.agent.history = [
            f'Start.\nAt "{obs[0]["viewpoint"]}" the view is a {obs[0]["obs_summary"]}'
        ]

    def _create_make_action_tool(self, llm):
        def _make_action(*args, **kwargs):
            action = args[0]
            feature = navigable = {}
            if action not in self.env.env.sims[0].navigable_dict.keys():
                history = f'No viewpoint "{action}"; stayed.'
                self.agent_executor.agent.history.append(history)
                return f"\nNo viewpoint '{action}'. Choose from {[key for key in navigable.keys()]}.\n\tCurrent Viewpoint:\n{feature}"
            return f'\nCurrent Viewpoint "{action}":\n{feature}'

        return _make_action

    def _create_back_trace_tool(self, llm):
        def _back_trace(*args, **kwargs):
            action = args[0]
            orientation = feature = ""
            if action not in self.env.env.sims[0].navigable_dict.keys():
                return f"\nNo viewpoint '{action}' to go back to.\n\tCurrent Orientation:\n{orientation}\n\tCurrent Viewpoint:\n{feature}"
            history = self.get_history(None, "Going back.")
            return history

        return _back_trace

    def make_equiv_action(self, actions):
        turned_angle, cur_heading, new_heading = 0.0, "", ""
        action_description = f"Turned {turned_angle:.2f} from {cur_heading} to {new_heading}."
        return action_description
