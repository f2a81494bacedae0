# A synthetic prompt manager of the official code's shape, written for the tests with invented
# sentences: `mapgpt prompts import-official` must find each part where the official file keeps it.


class OneStagePromptManager:
    def __init__(self, args):
        self.args = args
        self.history = [""]
        self.nodes_list = [[]]
        self.node_imgs = [[]]
        self.graph = [{}]
        self.trajectory = [[]]
        self.planning = [["No route drafted so far."]]

    def get_action_concept(self, rel_heading, rel_elevation):
        return "go forward"

    def make_action_prompt(self, obs, previous_angle):
        nodes_list, graph, trajectory, node_imgs = self.nodes_list, self.graph, self.trajectory, self.node_imgs
        batch_action_prompts, batch_cand_vpids = [], []
        for i, ob in enumerate(obs):
            cand_vpids, action_prompts = [], []
            if ob["viewpoint"] not in nodes_list[i]:
                nodes_list[i].append(ob["viewpoint"])
                node_imgs[i].append(None)
            trajectory[i].append(ob["viewpoint"])
            for cc in ob["candidate"]:
                cand_vpids.append(cc["viewpointId"])
                direction = cc["direction"]
                if cc["viewpointId"] not in nodes_list[i]:
                    nodes_list[i].append(cc["viewpointId"])
                    node_imgs[i].append(cc["image"])
                node_index = nodes_list[i].index(cc["viewpointId"])
                node_imgs[i][node_index] = cc["image"]
                action_text = direction + f" to Spot {node_index} shown in Picture {node_index}"
                action_prompts.append(action_text)
            batch_cand_vpids.append(cand_vpids)
            batch_action_prompts.append(action_prompts)
            if ob["viewpoint"] not in graph[i].keys():
                graph[i][ob["viewpoint"]] = cand_vpids
        return {"cand_vpids": batch_cand_vpids, "action_prompts": batch_action_prompts}

    def make_action_options(self, cand_inputs, t):
        action_options_batch, only_options_batch = [], []
        for action_prompts in cand_inputs["action_prompts"]:
            if t >= self.args.stop_after:
                action_prompts = ["halt"] + action_prompts
            full_action_options = [chr(j + 65) + ") " + action_prompts[j] for j in range(len(action_prompts))]
            action_options_batch.append(full_action_options)
            only_options_batch.append([chr(j + 65) for j in range(len(action_prompts))])
        return action_options_batch, only_options_batch

    def make_history(self, a_t, nav_input, t):
        for i in range(len(a_t)):
            last_action = nav_input["only_actions"][i][a_t[i]]
            if t == 0:
                self.history[i] += f"""move {str(t)} = {last_action}"""
            else:
                self.history[i] += f"""; move {str(t)} = {last_action}"""

    def make_map_prompt(self, i):
        trajectory, nodes_list, graph = self.trajectory[i], self.nodes_list[i], self.graph[i]
        no_dup_nodes = []
        trajectory_text = "Spots"
        graph_text = ""
        candidate_nodes = graph[trajectory[-1]]
        for node in trajectory:
            node_index = nodes_list.index(node)
            trajectory_text += f""" -> {node_index}"""
            if node not in no_dup_nodes:
                no_dup_nodes.append(node)
                adj_text = ""
                for adj_node in graph[node]:
                    adj_index = nodes_list.index(adj_node)
                    adj_text += f""" {adj_index};"""
                graph_text += f"""\nSpot {node_index} touches spots{adj_text}"""[:-1]
        graph_supp_text = ""
        supp_exist = None
        for node_index, node in enumerate(nodes_list):
            if node in trajectory or node in candidate_nodes:
                continue
            supp_exist = True
            graph_supp_text += f"""\nSpot {node_index} (Picture {node_index})"""
        if supp_exist is None:
            graph_supp_text = """Empty for now."""
        return trajectory_text, graph_text, graph_supp_text

    def make_r2r_prompts(self, obs, cand_inputs, t):
        who = """You are a test robot."""
        goal = """Reach the goal {named} in the words.""" + """ Pictures come with each step."""
        answer = """Reply with 'Thought', 'Distance', 'New Planning' and 'Action'."""
        task_description = f"""{who} {goal}\n{answer}"""
        init_history = "Nothing done yet."
        action_options_batch, only_options_batch = self.make_action_options(cand_inputs, t=t)
        prompt_batch = []
        for i in range(len(obs)):
            instruction = obs[i]["instruction"]
            trajectory_text, graph_text, graph_supp_text = self.make_map_prompt(i)
            if t == 0:
                prompt = f"""Words: {instruction}\nDone: {init_history}\nPath: {trajectory_text}\nLinks:{graph_text}\nOthers: {graph_supp_text}\nPlan so far:\n{self.planning[i][-1]}\nChoices at {str(t)}: {action_options_batch[i]}"""
            else:
                prompt = f"""Words: {instruction}\nDone: {self.history[i]}\nPath: {trajectory_text}\nLinks:{graph_text}\nOthers: {graph_supp_text}\nPlan so far:\n{self.planning[i][-1]}\nChoices at {str(t)}: {action_options_batch[i]}"""
            prompt_batch.append(prompt)
        return {
            "task_description": task_description,
            "prompts": prompt_batch,
            "only_options": only_options_batch,
            "action_options": action_options_batch,
            "only_actions": cand_inputs["action_prompts"],
        }

    def make_r2r_json_prompts(self, obs, cand_inputs, t):
        who = """You are a test robot."""
        answer = """Reply in JSON with 'Thought', 'New Planning' and 'Action'."""
        task_description = f"""{who}\n{answer}"""
        init_history = "Nothing done yet."
        action_options_batch, only_options_batch = self.make_action_options(cand_inputs, t=t)
        prompt_batch = []
        for i in range(len(obs)):
            instruction = obs[i]["instruction"]
            trajectory_text, graph_text, graph_supp_text = self.make_map_prompt(i)
            prompt = f"""Words: {instruction}\nDone: {init_history}\nPath: {trajectory_text}\nLinks:{graph_text}\nOthers: {graph_supp_text}\nPlan so far:\n{self.planning[i][-1]}\nChoices at {str(t)}: {action_options_batch[i]}"""
            prompt_batch.append(prompt)
        return {
            "task_description": task_description,
            "prompts": prompt_batch,
            "only_options": only_options_batch,
            "action_options": action_options_batch,
            "only_actions": cand_inputs["action_prompts"],
        }

    def parse_planning(self, nav_output):
        planning = "Plan missing."
        for output in nav_output:
            if "\nNew Planning:" in output:
                planning = output.split("\nNew Planning:")[1].split("\nAction:")[0].strip()
            planning = planning.replace("soon", "earlier").replace("Soon", "Earlier")
            self.planning[0].append(planning)
        return planning

    def parse_json_planning(self, json_output):
        planning = json_output.get("New Planning", "Plan missing.")
        self.planning[0].append(planning)
        return planning
